"""Encoding of telemetry messages (consumer side only): compact JSON, Zenoh keys, MCAP topics,
events as foxglove.Log."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from grc_hil.telemetry.schemas import LOG_LEVELS


def _default(obj: Any) -> Any:
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if tolist is not None:
        return tolist()
    if isinstance(obj, (set, tuple)):
        return list(obj)
    return str(obj)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    tolist = getattr(obj, "tolist", None)
    if tolist is not None:
        return _finite(tolist())
    return obj


_dumps = json.JSONEncoder(allow_nan=True, default=_default, separators=(",", ":")).encode


def _dumps_std(obj: Any) -> bytes:
    s = _dumps(obj)
    if "NaN" in s or "Infinity" in s:  # the scan is cheap; re-encode only when needed
        s = _dumps(_finite(obj))
    return s.encode("utf-8")


try:  # orjson is ~10x faster and writes NaN/inf as null itself
    import orjson as _orjson

    _OPTS = _orjson.OPT_SERIALIZE_NUMPY | _orjson.OPT_NON_STR_KEYS

    def dumps(obj: Any) -> bytes:
        """Compact UTF-8 JSON; NaN/inf become null; numpy arrays and scalars become numbers."""
        try:
            return _orjson.dumps(obj, default=_default, option=_OPTS)
        except TypeError:  # e.g. integers beyond 64 bit
            return _dumps_std(obj)

except ImportError:  # pragma: no cover - depends on the environment
    dumps = _dumps_std


def key_of(kind: str, node: str, axis: str | None = None) -> str | None:
    """Zenoh key of a message: grc/<node>/<axis>/state etc.; None for an unknown kind."""
    if kind in ("state", "command"):
        return f"grc/{node}/{axis}/{kind}"
    if kind == "loop":
        return f"grc/{node}/loop"
    if kind == "event":
        return f"grc/{node}/events"
    return None


def topic_of(kind: str, axis: str | None = None) -> str | None:
    """MCAP topic of a message: /grc/<axis>/state, /grc/<axis>/command, /grc/loop, /grc/events."""
    if kind in ("state", "command"):
        return f"/grc/{axis}/{kind}"
    if kind == "loop":
        return "/grc/loop"
    if kind == "event":
        return "/grc/events"
    return None


def to_foxglove_log(event: Mapping[str, Any], node: str, wall: float) -> dict:
    """An event payload as a foxglove.Log message: `name` is node[/axis], `file` the event code."""
    sec = int(wall)
    axis = event.get("axis")
    return {
        "timestamp": {"sec": max(0, sec), "nsec": max(0, min(int(round((wall - sec) * 1e9)), 999_999_999))},
        "level": LOG_LEVELS.get(str(event.get("level", "info")).lower(), 0),
        "message": str(event.get("message", "")),
        "name": f"{node}/{axis}" if axis else node,
        "file": str(event.get("code", "")),
        "line": 0,
    }
