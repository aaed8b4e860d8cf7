"""The daemon's config (`grc-hil run CONFIG`), validated with the same clear-error
standard as profiles: one line naming the file, the key path and what is wrong.

    node: rig1
    loop: {rate_hz, spin_s, overrun: skip|catch_up, catch_up_max, stats_window,
           status_interval_s}
    realtime: {policy: other|fifo|rr, priority, cpus, mlockall, gc: auto|freeze|idle, required}
    axes:
      - {name, profile, bus, controller: grc, group, autostart, safety: {error_burst,
         error_window, lost_streak}}
    telemetry: {zenoh: {config: FILE} | {mode, listen, connect}}   # optional
    logging: {mcap: FILE or DIR, rotate_mb, rotate_s, fsync: chunk|interval|none}  # optional
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from .control import CONTROLLER_NAMES
from .errors import ConfigError
from .profile import Profile, load_profile, load_yaml


@dataclass
class AxisConfig:
    name: str
    profile: Profile
    bus: str
    controller: str = "grc"
    group: str | None = None
    autostart: bool = True
    safety: dict = field(default_factory=dict)


@dataclass
class DaemonConfig:
    source: str
    text: str
    node: str
    loop: dict
    realtime: dict
    axes: list[AxisConfig]
    telemetry: dict | None
    logging: dict | None


_TOP = {"node", "loop", "realtime", "axes", "telemetry", "logging"}
_AXIS = {"name", "profile", "bus", "controller", "group", "autostart", "safety"}
_SAFETY = {"error_burst", "error_window", "lost_streak"}
_LOGGING = {"mcap", "rotate_mb", "rotate_s", "fsync", "chunk_kb"}


def load_config(path: str) -> DaemonConfig:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror}") from None
    try:
        raw = load_yaml(text)
    except Exception as exc:  # noqa: BLE001 - YAML errors come in many classes
        raise ConfigError(path, "", f"not valid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(raw, dict):
        raise ConfigError(path, "", "expected a mapping at the top")
    for k in raw:
        if k not in _TOP:
            raise ConfigError(path, str(k), f"unknown key; expected one of {sorted(_TOP)}")
    for k in ("node", "axes"):
        if k not in raw:
            raise ConfigError(path, k, "missing required key")
    node = raw["node"]
    if not isinstance(node, str) or not node or any(c in node for c in "/*?$# "):
        raise ConfigError(path, "node", f"expected a plain name (no / * ? $ # or spaces), got {node!r}")
    axes_raw = raw["axes"]
    if not isinstance(axes_raw, list) or not axes_raw:
        raise ConfigError(path, "axes", "expected a non-empty list of axes")
    base = os.path.dirname(os.path.abspath(path))
    axes, names = [], set()
    for i, a in enumerate(axes_raw):
        p = f"axes[{i}]"
        if not isinstance(a, dict):
            raise ConfigError(path, p, "expected a mapping")
        for k in a:
            if k not in _AXIS:
                raise ConfigError(path, f"{p}.{k}", f"unknown key; expected one of {sorted(_AXIS)}")
        for k in ("name", "profile", "bus"):
            if k not in a:
                raise ConfigError(path, f"{p}.{k}", "missing required key")
            if not isinstance(a[k], str) or not a[k]:
                raise ConfigError(path, f"{p}.{k}", f"expected a non-empty string, got {a[k]!r}")
        if a["name"] in names:
            raise ConfigError(path, f"{p}.name", f"axis name {a['name']!r} used twice")
        names.add(a["name"])
        ctrl = a.get("controller", "grc")
        if ctrl not in CONTROLLER_NAMES:
            raise ConfigError(path, f"{p}.controller", f"unknown controller {ctrl!r}; "
                                                       f"expected one of {list(CONTROLLER_NAMES)}")
        prof_path = a["profile"]
        cand = os.path.join(base, prof_path)
        prof = load_profile(cand if os.path.exists(cand) else prof_path)
        safety = a.get("safety", {}) or {}
        if not isinstance(safety, dict):
            raise ConfigError(path, f"{p}.safety", "expected a mapping")
        for k, v in safety.items():
            if k not in _SAFETY:
                raise ConfigError(path, f"{p}.safety.{k}", f"unknown key; expected one of {sorted(_SAFETY)}")
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "error_burst" else 1):
                raise ConfigError(path, f"{p}.safety.{k}", f"expected a positive integer, got {v!r}")
        auto = a.get("autostart", True)
        if not isinstance(auto, bool):
            raise ConfigError(path, f"{p}.autostart", f"expected true or false, got {auto!r}")
        grp = a.get("group")
        if grp is not None and not isinstance(grp, str):
            raise ConfigError(path, f"{p}.group", f"expected a name, got {grp!r}")
        axes.append(AxisConfig(a["name"], prof, a["bus"], ctrl, grp, auto, safety))
    for key in ("loop", "realtime", "telemetry", "logging"):
        v = raw.get(key)
        if v is not None and not isinstance(v, dict):
            raise ConfigError(path, key, "expected a mapping")
    logging_ = raw.get("logging")
    if logging_:
        for k in logging_:
            if k not in _LOGGING:
                raise ConfigError(path, f"logging.{k}", f"unknown key; expected one of {sorted(_LOGGING)}")
    return DaemonConfig(path, text, node, dict(raw.get("loop") or {}), dict(raw.get("realtime") or {}),
                        axes, raw.get("telemetry"), logging_)
