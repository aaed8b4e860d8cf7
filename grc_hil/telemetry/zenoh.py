"""Telemetry over Zenoh: per-cycle records in, JSON publications out; remote reference input.

Records (what the loop offers to every sink, one dict per cycle and axis; see
`grc_hil.runtime.handoff` for the non-blocking hand-off and the ownership rule):

    {"kind": "state", "node": str, "axis": str, "t": float, "wall": float, "cycle": int,
     "mode": "RUNNING" | "STARTING" | "SAFE" | "FAULT" | ...,
     "x": [..], "x_d": [..], "e": [..], "z": [..], "chi_hat": [..],
     "u": [..virtual and real inputs before the clip..], "u_sat": [..after the clip..],
     "saturated": [bool per entry of u], "state_names": [..], "units": [..],
     "u_names": [..] (optional, names of the entries of u)}
    {"kind": "command", "axis": str, "t": float, "cycle": int, "wall": float (optional),
     "commands": {"u_q": 1.2, ...}, "limits": {"u_q": [-48, 48], ...},
     "saturated": {"u_q": false, ...}}
    {"kind": "loop", "t": float, "cycle": int, "wall": float (optional),
     "read_us", "update_us", "write_us", "publish_us", "total_us", "wake_us": float,
     "overruns": int, "missed": int, "drops": {"zenoh": int, "mcap": int, ...}}
    {"kind": "event", "t": float, "wall": float (optional), "level": "debug|info|warning|error|fatal",
     "axis": str | None, "message": str, "code": str}

`t` is seconds on the loop's monotonic clock since start, `wall` Unix seconds. Arrays may be
lists or numpy arrays; the consumer thread converts them. Non-finite numbers become JSON
`null` (JSON has no NaN).

Publications (`grc/<node>/...`, UTF-8 JSON, encoding application/json), each payload is the
record without `kind`, plus `"schema"` and `"node"`:

    grc/<node>/<axis>/state    schema "grc_hil.state/1"
    grc/<node>/<axis>/command  schema "grc_hil.command/1"
    grc/<node>/loop            schema "grc_hil.runtime.loop/1", plus "telemetry": {"published",
                               "dropped", "queued", "errors"} of this publisher
    grc/<node>/events          schema "grc_hil.event/1"
    grc/<node>/status          queryable, schema "grc_hil.status/1": what the daemon's status
                               callback returns (profile, state, faults, counters) plus
                               "versions" and "telemetry" (publisher and reference counters)
    grc/<node>/alive           liveliness token while the publisher is open
    grc/<node>/reset           queryable, only when the daemon gives a reset handler: a query
                               with an empty payload resets every faulted axis, with
                               {"axis": "<axis>"} that axis; the reply (schema
                               "grc_hil.reset/1") says {"accepted": bool, "text": why}
    grc/<node>/<axis>/reference  input, only for axes whose profile enables it: a JSON number
                               (`0.25`) or an object {"schema": "grc_hil.reference/1",
                               "value": 0.25}; see `RemoteReference`.

`SCHEMAS` holds a JSON Schema (draft-07) per payload; the MCAP logger and the Foxglove live
view use the same ones.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import re
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from grc_hil import __version__
from grc_hil.errors import ConfigError
from grc_hil.inputs.remote import REFERENCE, RemoteReference
from grc_hil.runtime.handoff import RingSink

log = logging.getLogger(__name__)

# -- payload schemas -------------------------------------------------------------------------

STATE = "grc_hil.state/1"
COMMAND = "grc_hil.command/1"
LOOP = "grc_hil.runtime.loop/1"
EVENT = "grc_hil.event/1"
STATUS = "grc_hil.status/1"
RESET = "grc_hil.reset/1"
SCHEMA_OF_KIND = {"state": STATE, "command": COMMAND, "loop": LOOP, "event": EVENT}

_NUM = {"type": "number", "description": "null when not finite"}
_NUMS = {"type": "array", "items": _NUM}
_STRS = {"type": "array", "items": {"type": "string"}}
_COMMON = {
    "schema": {"type": "string", "description": "payload schema name and version"},
    "node": {"type": "string", "description": "daemon node name"},
    "t": {"type": "number", "description": "s, loop monotonic clock since start"},
    "wall": {"type": "number", "description": "Unix time, s"},
    "cycle": {"type": "integer", "description": "loop cycle counter"},
}


def _schema(title: str, props: dict, required: list[str], desc: str) -> dict:
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": title,
        "description": desc,
        "type": "object",
        "properties": {**_COMMON, **props},
        "required": required,
    }


SCHEMAS: dict[str, dict] = {
    STATE: _schema(
        STATE,
        {
            "axis": {"type": "string"},
            "mode": {"type": "string", "description": "loop mode, e.g. RUNNING, SAFE, FAULT"},
            "x": {**_NUMS, "description": "measured state x_j (units[j])"},
            "x_d": {**_NUMS, "description": "desired state x_jd (reference chain)"},
            "e": {**_NUMS, "description": "tracking error e_j = x_j - x_jd (eq. 20)"},
            "z": {**_NUMS, "description": "GRC error variables z_j (eq. 20)"},
            "chi_hat": {**_NUMS, "description": "adaptive gains chi_hat_v (eq. 22)"},
            "u": {**_NUMS, "description": "virtual and real inputs before saturation"},
            "u_sat": {**_NUMS, "description": "inputs after the clip Sat(u) (eq. 19)"},
            "saturated": {"type": "array", "items": {"type": "boolean"}},
            "state_names": _STRS,
            "units": _STRS,
            "u_names": _STRS,
        },
        ["schema", "node", "axis", "t", "cycle", "x", "x_d", "e"],
        "Per-cycle state of one axis under GRC",
    ),
    COMMAND: _schema(
        COMMAND,
        {
            "axis": {"type": "string"},
            "commands": {
                "type": "object",
                "additionalProperties": _NUM,
                "description": "real inputs written to the bus (after the clip)",
            },
            "limits": {
                "type": "object",
                "additionalProperties": {
                    "type": "array",
                    "items": {"type": "number"},
                    "minItems": 2,
                    "maxItems": 2,
                },
                "description": "[min, max] of each command from the profile",
            },
            "saturated": {"type": "object", "additionalProperties": {"type": "boolean"}},
        },
        ["schema", "node", "axis", "t", "cycle", "commands"],
        "Commands written to the bus for one axis",
    ),
    LOOP: _schema(
        LOOP,
        {
            **{
                k: {"type": "number", "description": "µs"}
                for k in ("read_us", "update_us", "write_us", "publish_us", "total_us", "wake_us")
            },
            "overruns": {"type": "integer"},
            "missed": {"type": "integer"},
            "drops": {
                "type": "object",
                "additionalProperties": {"type": "integer"},
                "description": "records dropped per sink because its hand-off was full",
            },
            "telemetry": {"type": "object", "description": "this publisher's counters"},
        },
        ["schema", "node", "t", "cycle", "total_us"],
        "Timing of one loop cycle",
    ),
    EVENT: _schema(
        EVENT,
        {
            "level": {"type": "string", "enum": ["debug", "info", "warning", "error", "fatal"]},
            "axis": {"type": ["string", "null"]},
            "message": {"type": "string"},
            "code": {"type": "string", "description": "stable machine-readable event code"},
        },
        ["schema", "node", "t", "level", "message", "code"],
        "An event of the daemon (mode change, fault, watchdog, logging trouble, ...)",
    ),
    STATUS: {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": STATUS,
        "type": "object",
        "properties": {
            "schema": {"type": "string"},
            "node": {"type": "string"},
            "profile": {},
            "state": {},
            "faults": {"type": "array"},
            "counters": {"type": "object"},
            "versions": {"type": "object"},
            "telemetry": {"type": "object"},
        },
        "required": ["schema", "node", "versions"],
    },
    REFERENCE: {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": REFERENCE,
        "type": "object",
        "properties": {"schema": {"const": REFERENCE}, "value": {"type": "number"}},
        "required": ["value"],
    },
}

# foxglove.Log, as published by foxglove/schemas, for the MCAP and live `events` channels.
FOXGLOVE_LOG_SCHEMA: dict = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of log message",
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

# -- encoding (consumer threads only) --------------------------------------------------------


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


def to_payload(record: Mapping[str, Any], node: str) -> dict:
    """The JSON payload of a record: the record without `kind`, with `schema` and `node`."""
    kind = record.get("kind")
    out = {"schema": SCHEMA_OF_KIND.get(kind, f"grc_hil.{kind}/1"), "node": record.get("node") or node}
    for k, v in record.items():
        if k != "kind" and k != "node":
            out[k] = v
    if kind == "event":
        out.setdefault("axis", None)
        out.setdefault("code", "")
        out["level"] = str(out.get("level", "info")).lower()
    return out


def key_of(record: Mapping[str, Any], node: str) -> str | None:
    """Zenoh key of a record: grc/<node>/<axis>/state etc.; None for an unknown kind."""
    kind = record.get("kind")
    if kind in ("state", "command"):
        return f"grc/{node}/{record['axis']}/{kind}"
    if kind == "loop":
        return f"grc/{node}/loop"
    if kind == "event":
        return f"grc/{node}/events"
    return None


def to_foxglove_log(record: Mapping[str, Any], node: str, wall: float) -> dict:
    """An event record as a foxglove.Log message: `name` is node[/axis], `file` the event code."""
    sec = int(wall)
    axis = record.get("axis")
    return {
        "timestamp": {"sec": sec, "nsec": min(int(round((wall - sec) * 1e9)), 999_999_999)},
        "level": LOG_LEVELS.get(str(record.get("level", "info")).lower(), 0),
        "message": str(record.get("message", "")),
        "name": f"{node}/{axis}" if axis else node,
        "file": str(record.get("code", "")),
        "line": 0,
    }


class WallClock:
    """Log time of records: `wall` when the record has it, else `t` plus the last known offset."""

    def __init__(self) -> None:
        self.offset: float | None = None

    def __call__(self, record: Mapping[str, Any]) -> float:
        wall = record.get("wall")
        t = record.get("t")
        if isinstance(wall, (int, float)):
            if isinstance(t, (int, float)):
                self.offset = float(wall) - float(t)
            return float(wall)
        if isinstance(t, (int, float)) and self.offset is not None:
            return float(t) + self.offset
        return time.time()


_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def check_name(value: Any, what: str, source: str = "telemetry", keypath: str = "") -> str:
    """Node and axis names become key-expression chunks: letters, digits, `_`, `-`, `.`."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigError(
            source,
            keypath or what,
            f"{what} {value!r} must be letters, digits, '_', '-' or '.' (it is part of a Zenoh key)",
        )
    return value


# -- Zenoh configuration ---------------------------------------------------------------------


def zenoh_config_text(
    mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None
) -> str:
    """JSON5 text of a loopback-friendly config: no multicast scouting, no gossip, explicit endpoints."""
    if mode not in ("peer", "client", "router"):
        raise ConfigError("zenoh config", "mode", f"mode {mode!r} must be peer, client or router")
    cfg: dict[str, Any] = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if listen is not None:
        cfg["listen"] = {"endpoints": list(listen)}
    if connect is not None:
        cfg["connect"] = {"endpoints": list(connect)}
    return json.dumps(cfg)


def load_zenoh_config(config: Any):
    """A `zenoh.Config` from a path to a JSON5 file, JSON5 text, a dict, or a zenoh.Config."""
    import zenoh

    if isinstance(config, zenoh.Config):
        return config
    try:
        if config is None:
            return zenoh.Config()
        if isinstance(config, Mapping):
            return zenoh.Config.from_json5(json.dumps(dict(config)))
        text = str(config)
        if not text.lstrip().startswith("{"):
            if not os.path.exists(text):
                raise ConfigError(text, "", "Zenoh config file not found")
            return zenoh.Config.from_file(text)
        return zenoh.Config.from_json5(text)
    except ConfigError:
        raise
    except Exception as exc:  # zenoh reports bad configs as ZError
        src = config if isinstance(config, str) and len(config) < 200 else "zenoh config"
        raise ConfigError(str(src), "", f"invalid Zenoh config: {exc}") from None


def versions() -> dict[str, str]:
    out = {"grc_hil": __version__, "python": platform.python_version()}
    try:
        from importlib.metadata import version

        out["zenoh"] = version("eclipse-zenoh")
    except Exception as exc:
        log.warning("out['zenoh'] = version('eclipse-zenoh') failed: %s", exc)
    return out


class ZenohTelemetry(RingSink):
    """Publishes loop records on Zenoh from its own thread; status queryable; liveliness token.

    >>> tel = ZenohTelemetry("rig1", "tools/zenoh/client.json5", status=daemon.status)
    >>> tel.start(); ...; tel.offer(record)  # loop side, never blocks
    >>> tel.close()

    `status` is a callable returning a JSON-able dict (profile, state, faults, counters); it
    runs in a Zenoh thread on each query. `references` maps axis -> RemoteReference: a
    subscriber on `grc/<node>/<axis>/reference` is declared only for enabled ones.
    `reset` (axis or None → (accepted, text)) answers `grc/<node>/reset` queries; it runs in a
    Zenoh thread and may wait for the loop (the supervisor's reset future).
    `congestion` "block" (default) makes the publisher thread wait for a slow network rather
    than lose samples (the ring absorbs the wait; only a full ring drops, counted); "drop"
    lets Zenoh drop under congestion.
    """

    sink_name = "zenoh"

    def __init__(
        self,
        node: str,
        config: Any = None,
        *,
        status: Callable[[], dict] | None = None,
        references: Mapping[str, RemoteReference] | None = None,
        reset: Callable[[str | None], tuple[bool, str]] | None = None,
        ring_size: int = 65536,
        congestion: str = "block",
        express: bool = False,
    ):
        super().__init__(ring_size, name=f"zenoh-{node}")
        self.node = check_name(node, "node")
        self._config = config
        self._status = status
        self._reset = reset
        self.resets = 0
        self.references = dict(references or {})
        for axis in self.references:
            check_name(axis, "axis")
        if congestion not in ("block", "drop"):
            raise ConfigError("telemetry", "congestion", "must be 'block' or 'drop'")
        self._congestion = congestion
        self._express = express
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._decls: list[Any] = []
        self.published = 0
        self.publish_errors = 0
        self.queries = 0
        self.query_errors = 0
        self._lock = threading.Lock()

    def set_status_provider(self, status: Callable[[], dict]) -> None:
        self._status = status

    def set_reset_handler(self, reset: Callable[[str | None], tuple[bool, str]]) -> None:
        """Answer `grc/<node>/reset` with `reset(axis)` (declared now if the session is open)."""
        first = self._reset is None
        self._reset = reset
        if first and self._session is not None:
            self._decls.append(self._session.declare_queryable(f"grc/{self.node}/reset", self._on_reset))

    def start(self) -> ZenohTelemetry:
        import zenoh

        cfg = load_zenoh_config(self._config)
        try:
            self._session = zenoh.open(cfg)
        except Exception as exc:
            raise ConfigError("zenoh", "", f"cannot open a Zenoh session: {exc}") from None
        s = self._session
        self._zenoh = zenoh
        self._decls.append(s.liveliness().declare_token(f"grc/{self.node}/alive"))
        self._decls.append(s.declare_queryable(f"grc/{self.node}/status", self._on_query))
        if self._reset is not None:
            self._decls.append(s.declare_queryable(f"grc/{self.node}/reset", self._on_reset))
        for axis, ref in self.references.items():
            if ref.config.enabled:
                key = f"grc/{self.node}/{axis}/reference"
                self._decls.append(s.declare_subscriber(key, self._make_ref_cb(ref)))
        self._start_thread()
        return self

    def __enter__(self) -> ZenohTelemetry:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def _make_ref_cb(ref: RemoteReference):
        def cb(sample) -> None:
            try:
                ref.feed(sample.payload.to_bytes())
            except Exception:
                ref.garbage += 1

        return cb

    def _publisher(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:
            z = self._zenoh
            cc = z.CongestionControl.BLOCK if self._congestion == "block" else z.CongestionControl.DROP
            pub = self._session.declare_publisher(
                key, encoding=z.Encoding.APPLICATION_JSON, congestion_control=cc, express=self._express
            )
            self._pubs[key] = pub
        return pub

    def _handle(self, batch: list[dict]) -> None:
        node = self.node
        for rec in batch:
            try:
                key = key_of(rec, node)
                if key is None:
                    continue
                payload = to_payload(rec, node)
                if rec.get("kind") == "loop":
                    payload["telemetry"] = self._own_counters()
                self._publisher(key).put(dumps(payload))
                self.published += 1
            except Exception as exc:
                self.publish_errors += 1
                self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def _own_counters(self) -> dict[str, int]:
        return {
            "published": self.published,
            "dropped": self._ring.drops,
            "queued": len(self._ring),
            "errors": self.publish_errors,
        }

    def _on_query(self, query) -> None:
        self.queries += 1
        try:
            body = dict(self._status() if self._status else {})
            body["schema"] = STATUS
            body["node"] = self.node
            body.setdefault("versions", versions())
            body["telemetry"] = {
                **self._own_counters(),
                "references": {a: r.counters for a, r in self.references.items()},
            }
            query.reply(
                f"grc/{self.node}/status", dumps(body), encoding=self._zenoh.Encoding.APPLICATION_JSON
            )
        except Exception as exc:
            self.query_errors += 1
            try:
                query.reply_err(dumps({"error": f"{type(exc).__name__}: {exc}"}))
            except Exception as exc:
                log.warning("query.reply_err(dumps({'error': f'{type(exc).__... failed: %s", exc)

    def _on_reset(self, query) -> None:
        """A reset request: `{"axis": name}` or nothing (every faulted axis)."""
        self.resets += 1
        axis = None
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            if raw.strip():
                body = json.loads(raw)
                axis = body.get("axis") if isinstance(body, dict) else None
                if axis is not None and not isinstance(axis, str):
                    raise ValueError("axis must be a string")
            assert self._reset is not None
            ok, text = self._reset(axis)
        except Exception as exc:
            ok, text = False, f"bad reset request: {type(exc).__name__}: {exc}"
        try:
            query.reply(
                f"grc/{self.node}/reset",
                dumps({"schema": RESET, "node": self.node, "axis": axis, "accepted": bool(ok), "text": text}),
                encoding=self._zenoh.Encoding.APPLICATION_JSON,
            )
        except Exception as exc:
            log.warning("reset reply failed: %s", exc)

    def publish_event(
        self, level: str, message: str, code: str, axis: str | None = None, t: float | None = None
    ) -> bool:
        """Convenience for non-loop code: queue an event record."""
        return self.offer(
            {
                "kind": "event",
                "t": time.monotonic() if t is None else t,
                "wall": time.time(),
                "level": level,
                "axis": axis,
                "message": message,
                "code": code,
            }
        )

    @property
    def counters(self) -> dict[str, Any]:
        return {
            **self._own_counters(),
            "queries": self.queries,
            "query_errors": self.query_errors,
            "handler_errors": self.handler_errors,
        }

    def close(self) -> None:
        with self._lock:
            self._join()
            for d in reversed(self._decls):
                try:
                    d.undeclare()
                except Exception as exc:
                    log.warning("d.undeclare() failed: %s", exc)
            self._decls.clear()
            for p in self._pubs.values():
                try:
                    p.undeclare()
                except Exception as exc:
                    log.warning("p.undeclare() failed: %s", exc)
            self._pubs.clear()
            if self._session is not None:
                try:
                    self._session.close()
                except Exception as exc:
                    log.warning("self._session.close() failed: %s", exc)
                self._session = None


def query_status(session, node: str = "*", timeout: float = 2.0) -> dict[str, dict]:
    """Ask `grc/<node>/status` and return {node: status dict}; unparsable replies are skipped."""
    out: dict[str, dict] = {}
    for reply in session.get(f"grc/{node}/status", timeout=timeout):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            body = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        out[str(body.get("node", ok.key_expr))] = body
    return out


def request_reset(session, node: str, axis: str | None = None, timeout: float = 5.0) -> dict | None:
    """Ask `grc/<node>/reset` (every faulted axis, or `axis`); the reply dict or None when
    nobody answered (no such node, no reset queryable, or not allowed to ask)."""
    payload = json.dumps({"axis": axis}) if axis is not None else ""
    for reply in session.get(f"grc/{node}/reset", payload=payload, timeout=timeout):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            body = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(body, dict):
            return body
    return None
