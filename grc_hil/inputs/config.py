"""The `reference: {kind: joystick, ...}` config section: validation and source factory.

    reference:
      kind: joystick
      source:                       # one of
        {kind: js, device: /dev/input/js0}
        {kind: evdev, device: /dev/input/event5}
        {kind: j1939, bus: "socketcan:channel=can0", source_address: 0x13, dbc: path?}
        {kind: zenoh, ...}          # keys passed to the Zenoh feed (grc_hil.telemetry.zenoh)
        {kind: file, path: sessions/run1.jsonl}
      axis: 1                       # index (js/evdev/file), 0/1 or x/y (j1939), 0 (zenoh)
      invert: true                  # default false
      dead_band: 0.05               # fraction of stroke, [0, 0.5], default 0.05
      expo: 0.3                     # [0, 1], default 0
      v_max: 2.0                    # velocity at full stroke, profile units/s (default:
                                    # the profile's velocity limit)
      a_max: 8.0                    # acceleration bound, units/s² (required unless given)
      deadman_ms: 200               # stale-input timeout, default 200
      enable_button: 0              # button index that must be held, or "none" (default)
      rearm_at_neutral: true        # after a deadman, wait for the stick in the dead band

Every bad value is a ConfigError(source, keypath, message).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from grc_hil.errors import ConfigError
from grc_hil.inputs.shaping import ShaperParams

SOURCE_KINDS = ("js", "evdev", "j1939", "zenoh", "file")
_TOP_KEYS = {
    "kind",
    "source",
    "axis",
    "invert",
    "dead_band",
    "expo",
    "v_max",
    "a_max",
    "deadman_ms",
    "enable_button",
    "rearm_at_neutral",
}
_SOURCE_KEYS = {
    "js": {"kind", "device"},
    "evdev": {"kind", "device"},
    "j1939": {"kind", "bus", "source_address", "dbc"},
    "file": {"kind", "path"},
    "zenoh": None,
}  # zenoh: passed through


@dataclass(slots=True)
class JoystickConfig:
    source: dict
    params: ShaperParams
    origin: str = "config"
    keypath: str = "reference"
    extra: dict = field(default_factory=dict)


def parse_joystick_config(
    cfg,
    source: str = "config",
    keypath: str = "reference",
    *,
    v_max: float | None = None,
    a_max: float | None = None,
    source_override: dict | None = None,
) -> JoystickConfig:
    """Validate a joystick reference section. `v_max`/`a_max` are defaults from the
    profile; `source_override` replaces the source (e.g. `sim --joystick FILE`)."""
    if not isinstance(cfg, dict):
        raise ConfigError(source, keypath, "expected a mapping")
    if cfg.get("kind", "joystick") != "joystick":
        raise ConfigError(source, f"{keypath}.kind", f"expected 'joystick', got {cfg.get('kind')!r}")
    unknown = set(cfg) - _TOP_KEYS
    if unknown:
        raise ConfigError(
            source, f"{keypath}.{sorted(unknown)[0]}", f"unknown key (known: {', '.join(sorted(_TOP_KEYS))})"
        )
    src = _source(
        source_override if source_override is not None else cfg.get("source"), source, f"{keypath}.source"
    )
    kind = src["kind"]

    def kp(k):
        return f"{keypath}.{k}"

    axis = cfg.get("axis", 0)
    if kind == "j1939" and isinstance(axis, str) and axis.lower() in ("x", "y"):
        axis = "xy".index(axis.lower())
    if not _is_int(axis) or not 0 <= axis < 256:
        raise ConfigError(source, kp("axis"), f"must be an axis index 0..255, got {axis!r}")
    if kind == "j1939" and axis > 1:
        raise ConfigError(source, kp("axis"), "BJM1 has two axes: 0 (x) or 1 (y)")
    if kind == "zenoh" and axis != 0:
        raise ConfigError(source, kp("axis"), "the Zenoh reference feed has one axis: 0")
    invert = cfg.get("invert", False)
    if not isinstance(invert, bool):
        raise ConfigError(source, kp("invert"), f"must be true or false, got {invert!r}")
    d = _num(cfg.get("dead_band", 0.05), source, kp("dead_band"), 0.0, 0.5)
    e = _num(cfg.get("expo", 0.0), source, kp("expo"), 0.0, 1.0)
    vm = cfg.get("v_max", v_max)
    if vm is None:
        raise ConfigError(source, kp("v_max"), "missing (velocity at full stroke, units/s)")
    vm = _num(vm, source, kp("v_max"), 0.0, math.inf, open_low=True)
    am = cfg.get("a_max", a_max)
    if am is None:
        raise ConfigError(source, kp("a_max"), "missing (acceleration bound, units/s²)")
    am = _num(am, source, kp("a_max"), 0.0, math.inf, open_low=True)
    dm = _num(cfg.get("deadman_ms", 200), source, kp("deadman_ms"), 0.0, 60_000.0, open_low=True)
    eb = cfg.get("enable_button", "none")
    if eb is None or (isinstance(eb, str) and eb.lower() == "none"):
        eb = None
    elif not _is_int(eb) or eb < 0:
        raise ConfigError(source, kp("enable_button"), f'must be a button index >= 0 or "none", got {eb!r}')
    elif kind == "j1939" and eb > 11:
        raise ConfigError(source, kp("enable_button"), "BJM1 has buttons 0..11 (J1939 buttons 1..12)")
    elif kind == "zenoh" and eb != 0:
        raise ConfigError(source, kp("enable_button"), 'the Zenoh feed has one enable flag: 0 or "none"')
    rearm = cfg.get("rearm_at_neutral", True)
    if not isinstance(rearm, bool):
        raise ConfigError(source, kp("rearm_at_neutral"), f"must be true or false, got {rearm!r}")
    params = ShaperParams(
        axis=axis,
        invert=invert,
        dead_band=d,
        expo=e,
        v_max=vm,
        a_max=am,
        deadman_s=dm / 1000.0,
        enable_button=eb,
        rearm_at_neutral=rearm,
    )
    return JoystickConfig(src, params, source, keypath)


def _source(src, source: str, keypath: str) -> dict:
    if not isinstance(src, dict):
        raise ConfigError(
            source, keypath, "missing or not a mapping (e.g. {kind: js, device: /dev/input/js0})"
        )
    kind = src.get("kind")
    if kind not in SOURCE_KINDS:
        raise ConfigError(
            source, f"{keypath}.kind", f"must be one of {', '.join(SOURCE_KINDS)}, got {kind!r}"
        )
    allowed = _SOURCE_KEYS[kind]
    if allowed is not None and set(src) - allowed:
        bad = sorted(set(src) - allowed)[0]
        raise ConfigError(
            source,
            f"{keypath}.{bad}",
            f"unknown key for a {kind} source (known: {', '.join(sorted(allowed))})",
        )
    out = dict(src)
    if kind in ("js", "evdev"):
        if not isinstance(src.get("device"), str) or not src["device"]:
            raise ConfigError(source, f"{keypath}.device", "missing device path (e.g. /dev/input/js0)")
    elif kind == "file":
        if not isinstance(src.get("path"), (str, os.PathLike)) or not str(src["path"]):
            raise ConfigError(source, f"{keypath}.path", "missing session file path")
    elif kind == "j1939":
        from grc_hil.inputs.j1939 import parse_bus_spec

        parse_bus_spec(src.get("bus"), source, f"{keypath}.bus")
        sa = src.get("source_address")
        if isinstance(sa, str):
            try:
                sa = int(sa, 0)
            except ValueError:
                raise ConfigError(source, f"{keypath}.source_address", f"not a number: {sa!r}") from None
        if sa is not None and (not _is_int(sa) or not 0 <= sa <= 253):
            raise ConfigError(source, f"{keypath}.source_address", f"must be 0..253 (0xFD), got {sa!r}")
        out["source_address"] = sa
    return out


def make_source(
    src: dict,
    *,
    feed_factory=None,
    base_dir: str | os.PathLike | None = None,
    origin: str = "config",
    keypath: str = "reference.source",
):
    """Open the source a validated `source` mapping names."""
    kind = src["kind"]
    if kind == "js":
        from grc_hil.inputs.jsdev import JsDeviceSource

        return JsDeviceSource(src["device"])
    if kind == "evdev":
        from grc_hil.inputs.evdev_source import EvdevSource

        return EvdevSource(src["device"])
    if kind == "j1939":
        from grc_hil.inputs.j1939 import J1939JoystickSource

        return J1939JoystickSource(
            src["bus"], source_address=src.get("source_address"), dbc=_resolve(src.get("dbc"), base_dir)
        )
    if kind == "file":
        from grc_hil.inputs.session import FileJoystickSource

        return FileJoystickSource(_resolve(src["path"], base_dir))
    if kind == "zenoh":
        from grc_hil.inputs.feed import FeedSource

        if feed_factory is None:
            raise ConfigError(
                origin,
                keypath,
                "a zenoh reference needs the telemetry session (available in `grc-hil run`, not here)",
            )
        return FeedSource(feed_factory({k: v for k, v in src.items() if k != "kind"}))
    raise ConfigError(origin, f"{keypath}.kind", f"unknown source kind {kind!r}")


def _resolve(p, base_dir):
    if p is None:
        return None
    p = Path(p)
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    return str(p)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _num(v, source, keypath, lo, hi, open_low=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(source, keypath, f"must be a finite number, got {v!r}")
    if (v <= lo if open_low else v < lo) or v > hi:
        lo_s = f"> {lo:g}" if open_low else f">= {lo:g}"
        rng = lo_s if hi == math.inf else f"{lo_s} and <= {hi:g}"
        raise ConfigError(source, keypath, f"must be {rng}, got {v!r}")
    return float(v)
