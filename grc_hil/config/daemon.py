"""The daemon's config (`grc-hil run CONFIG`), validated with the same clear-error
standard as profiles: one line naming the file, the key path and what is wrong.

    node: rig1
    loop: {rate_hz, spin_s, overrun: skip|catch_up, catch_up_max, stats_window,
           status_interval_s, reset_wait_s}
    realtime: {policy: other|fifo|rr, priority, cpus, mlockall, gc: auto|freeze|idle,
               switch_interval_s (default in `run`: 0.0005, sys.setswitchinterval), timer_slack_ns,
               cpu_dma_latency_us (held in /dev/cpu_dma_latency; 0 for dedicated cores),
               required}
    axes:
      - {name, profile, bus, controller: grc, group, autostart, safety: {error_burst,
         error_window, lost_streak},
         reference: {kind: joystick, source: {...}, axis, invert, dead_band, expo, v_max,
                     a_max, deadman_ms, enable_button, rearm_at_neutral}}   # optional
    telemetry: {zenoh: {config: FILE} | {mode, listen, connect}, + status: full|dashboard  # optional
                foxglove: {enabled, host, port}}                          # optional
    logging: {mcap: FILE or DIR, rotate_mb, rotate_s, fsync: chunk|interval|none,
              max_total_mb, max_age_days (retention of a DIR, oldest files first)}  # optional

`axes[i].reference` (a joystick, grc_hil.inputs.config) replaces the profile's reference;
without it, a profile whose `reference.remote.enabled` is true is driven from
`grc/<node>/<axis>/reference` (grc_hil.telemetry.zenoh.RemoteReference); both need
`telemetry.zenoh` when they use Zenoh. systemd/grc-hil.yaml documents every key.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from grc_hil.config.profile import NAME_RE, PLAIN_NAME, Profile, load_profile, read_yaml
from grc_hil.control import CONTROLLER_NAMES
from grc_hil.errors import ConfigError, unknown_key
from grc_hil.files import bounded_number


@dataclass
class AxisConfig:
    name: str
    profile: Profile
    bus: str
    controller: str = "grc"
    group: str | None = None
    autostart: bool = True
    safety: dict = field(default_factory=dict)
    reference: Any = None  # JoystickConfig from axes[i].reference, or None
    remote: object = None  # RemoteReferenceConfig of the profile (enabled), or None
    keypath: str = ""  # axes[i], for messages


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
_AXIS = {"name", "profile", "bus", "controller", "group", "autostart", "safety", "reference"}
_TELEMETRY = {"zenoh", "foxglove"}
_FOXGLOVE = {"enabled", "host", "port"}
MAX_SAFETY_COUNT = 1_000_000  # error_burst, error_window, lost_streak: cycles (17 min at 1 kHz)
_SAFETY = {"error_burst", "error_window", "lost_streak"}
_LOGGING = {"mcap", "rotate_mb", "rotate_s", "fsync", "chunk_kb", "max_total_mb", "max_age_days"}


def _plain(name: object) -> bool:
    return isinstance(name, str) and NAME_RE.match(name) is not None


def load_config(path: str) -> DaemonConfig:
    text, raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(path, "", "expected a mapping at the top")
    for k in raw:
        if k not in _TOP:
            raise ConfigError(path, str(k), unknown_key(k, _TOP))
    for k in ("node", "axes"):
        if k not in raw:
            raise ConfigError(path, k, "missing required key")
    node = raw["node"]
    if not _plain(node):
        raise ConfigError(path, "node", f"expected {PLAIN_NAME}, got {node!r}")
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
                raise ConfigError(path, f"{p}.{k}", unknown_key(k, _AXIS))
        for k in ("name", "profile", "bus"):
            if k not in a:
                raise ConfigError(path, f"{p}.{k}", "missing required key")
            if not isinstance(a[k], str) or not a[k]:
                raise ConfigError(path, f"{p}.{k}", f"expected a non-empty string, got {a[k]!r}")
        if not _plain(a["name"]):  # a segment of grc/<node>/<axis>/... and of the MCAP topics
            raise ConfigError(path, f"{p}.name", f"expected {PLAIN_NAME}, got {a['name']!r}")
        if a["name"] in names:
            raise ConfigError(path, f"{p}.name", f"axis name {a['name']!r} used twice")
        names.add(a["name"])
        ctrl = a.get("controller", "grc")
        if ctrl not in CONTROLLER_NAMES:
            raise ConfigError(
                path,
                f"{p}.controller",
                f"unknown controller {ctrl!r}; expected one of {list(CONTROLLER_NAMES)}",
            )
        prof_path = a["profile"]
        cand = os.path.join(base, prof_path)
        try:
            prof = load_profile(cand if os.path.exists(cand) else prof_path)
        except ConfigError as exc:  # name the config's key too, not only the profile's
            raise ConfigError(path, f"{p}.profile", str(exc)) from None
        safety = a.get("safety", {}) or {}
        if not isinstance(safety, dict):
            raise ConfigError(path, f"{p}.safety", "expected a mapping")
        for k, v in safety.items():
            if k not in _SAFETY:
                raise ConfigError(path, f"{p}.safety.{k}", unknown_key(k, _SAFETY))
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "error_burst" else 1):
                raise ConfigError(path, f"{p}.safety.{k}", f"expected a positive integer, got {v!r}")
            if v > MAX_SAFETY_COUNT:
                raise ConfigError(path, f"{p}.safety.{k}", f"must be ≤ {MAX_SAFETY_COUNT}, got {v!r}")
        auto = a.get("autostart", True)
        if not isinstance(auto, bool):
            raise ConfigError(path, f"{p}.autostart", f"expected true or false, got {auto!r}")
        grp = a.get("group")
        if grp is not None and not isinstance(grp, str):
            raise ConfigError(path, f"{p}.group", f"expected a name, got {grp!r}")
        axes.append(AxisConfig(a["name"], prof, a["bus"], ctrl, grp, auto, safety, keypath=p))
        axes[-1].reference, axes[-1].remote = _axis_reference(a.get("reference"), prof, path, p)
    for key in ("loop", "realtime", "telemetry", "logging"):
        v = raw.get(key)
        if v is not None and not isinstance(v, dict):
            raise ConfigError(path, key, "expected a mapping")
    tel = raw.get("telemetry") or {}
    for k in tel:
        if k not in _TELEMETRY:
            raise ConfigError(path, f"telemetry.{k}", unknown_key(k, _TELEMETRY))
    _check_foxglove(tel.get("foxglove"), path)
    zen = tel.get("zenoh")
    if isinstance(zen, dict) and zen.get("status", "full") not in ("full", "dashboard"):
        raise ConfigError(
            path,
            "telemetry.zenoh.status",
            f"expected full or dashboard (what grc/<node>/status tells), got {zen.get('status')!r}",
        )
    if tel.get("zenoh") is None:
        for ax in axes:
            if ax.reference is not None and ax.reference.source["kind"] == "zenoh":
                raise ConfigError(
                    path,
                    f"{ax.keypath}.reference.source",
                    "a zenoh reference source needs telemetry.zenoh (the session "
                    "that subscribes to grc/<node>/<axis>/reference)",
                )
            if ax.remote is not None:
                raise ConfigError(
                    path,
                    f"{ax.keypath}.profile",
                    f"profile {ax.profile.name!r} enables reference.remote, which "
                    "needs telemetry.zenoh in this config",
                )
    logging_ = raw.get("logging")
    if logging_:
        for k in logging_:
            if k not in _LOGGING:
                raise ConfigError(path, f"logging.{k}", unknown_key(k, _LOGGING))
        for k in ("max_total_mb", "max_age_days"):
            v = logging_.get(k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
                raise ConfigError(path, f"logging.{k}", f"expected a number > 0, got {v!r}")
            if v is not None and str(logging_.get("mcap", "")).endswith(".mcap"):
                raise ConfigError(
                    path, f"logging.{k}", "retention needs logging.mcap to be a directory, not a file"
                )
        for k, hi in (
            ("rotate_mb", 1e6),
            ("rotate_s", 1e7),
            ("chunk_kb", 1e5),
            ("max_total_mb", 1e9),
            ("max_age_days", 1e5),
        ):
            if logging_.get(k) is not None:
                bounded_number(logging_[k], path, f"logging.{k}", 0.0, hi, lo_open=True)
    return DaemonConfig(
        path,
        text,
        node,
        dict(raw.get("loop") or {}),
        dict(raw.get("realtime") or {}),
        axes,
        raw.get("telemetry"),
        logging_,
    )


def unadvised(cfg: DaemonConfig) -> list[str]:
    """One line per axis whose profile leaves state scales to `grc-hil advise` (`scale:
    auto`, or no `scale`): those states run in their signal's own unit until advised."""
    out = []
    for a in cfg.axes:
        auto = [f"x{j}" for j, s in enumerate(a.profile.control.states, 1) if s.auto]
        if auto:
            src = a.profile.source
            out.append(
                f"{cfg.source}: {a.keypath}.profile: {src}: {', '.join(auto)} have no scale "
                f"(scale: auto), so axis {a.name} runs them in the signal's own unit; run "
                f"`grc-hil advise {src} --out FILE` to choose them"
            )
    return out


def other_rates(cfg: DaemonConfig, rate_hz: float) -> list[str]:
    """One line per axis whose profile's control law is set for another rate than the
    loop's `rate_hz`: its laws advance by the profile's period every cycle (GRC's adaptive
    and integral layers, PID's integral and derivative), so the gains act as if retuned."""
    out = []
    for a in cfg.axes:
        own = a.profile.control.rate_hz
        if own != rate_hz:
            out.append(
                f"{cfg.source}: {a.keypath}.profile: {a.profile.source}: its control law is set "
                f"for {own:g} Hz, the loop runs at {rate_hz:g} Hz: axis {a.name}'s laws advance "
                f"by {1e3 / own:g} ms per {1e3 / rate_hz:g} ms cycle; set loop.rate_hz to "
                f"{own:g} or the profile's rate_hz to {rate_hz:g} (and re-tune)"
            )
    return out


def in_process_buses(cfg: DaemonConfig) -> list[str]:
    """One line per axis on a bus that reaches no other process: unless something in the
    daemon's own process serves the device side, nothing answers and the axis waits in INIT."""
    from grc_hil.bus.spec import parse_spec, process_local

    out = []
    for a in cfg.axes:
        try:
            spec = parse_spec(a.bus)
        except ConfigError:
            continue  # refused where the bus is opened, with the reason
        kind = process_local(spec)
        if kind is not None:
            out.append(
                f"{cfg.source}: {a.keypath}.bus: {kind} reaches only this process: a device or "
                f"`grc-hil emulate` in another process cannot answer axis {a.name} (it waits in "
                "INIT); use socketcan, ecat-udp or ecat-eth"
            )
    return out


def config_warnings(cfg: DaemonConfig, rate_hz: float) -> list[str]:
    """What `check CONFIG` and `run` warn of for a config whose loop runs at `rate_hz`:
    unadvised scales, another rate than a profile's, an axis on an in-process bus."""
    return unadvised(cfg) + other_rates(cfg, rate_hz) + in_process_buses(cfg)


def _axis_reference(ref, prof, path: str, p: str):
    """(JoystickConfig or None, RemoteReferenceConfig or None) of one axis.

    `axes[i].reference` (a joystick) replaces the profile's reference, its remote input
    included; otherwise the profile's `reference.remote`, when enabled, drives the axis."""
    from grc_hil.inputs.config import parse_joystick_config
    from grc_hil.inputs.reference import _limit
    from grc_hil.inputs.remote import RemoteReferenceConfig

    section = dict(prof.reference_section or {})
    if ref is not None:
        if not isinstance(ref, dict):
            raise ConfigError(
                path,
                f"{p}.reference",
                "expected a mapping, e.g. {kind: joystick, source: {kind: js, device: /dev/input/js0}}",
            )
        if ref.get("kind") != "joystick":
            raise ConfigError(
                path,
                f"{p}.reference.kind",
                f"expected 'joystick' (trajectories belong in the profile), got {ref.get('kind')!r}",
            )
        if section.get("error_state", "x1") != "x2":
            raise ConfigError(
                path,
                f"{p}.reference",
                f"a joystick gives a velocity reference, but profile "
                f"{prof.name!r} tracks error_state x1 (position)",
            )
        given = section.get("limits")
        limits: dict = given if isinstance(given, dict) else {}
        jc = parse_joystick_config(
            ref,
            path,
            f"{p}.reference",
            v_max=_limit(limits, ("v_max", "velocity")),
            a_max=_limit(limits, ("a_max", "acceleration")),
        )
        if jc.source["kind"] == "zenoh":
            for k in set(jc.source) - {"kind", "max_msgs_per_s"}:
                raise ConfigError(
                    path,
                    f"{p}.reference.source.{k}",
                    "unknown key for a zenoh source (known: kind, max_msgs_per_s; the "
                    "deadman is reference.deadman_ms)",
                )
            RemoteReferenceConfig.from_dict(
                {
                    "enabled": True,
                    "min": -1.0,
                    "max": 1.0,
                    **(
                        {"max_msgs_per_s": jc.source["max_msgs_per_s"]}
                        if "max_msgs_per_s" in jc.source
                        else {}
                    ),
                },
                path,
                f"{p}.reference.source",
            )
        jc.extra["base_dir"] = os.path.dirname(os.path.abspath(path))
        return jc, None
    remote = RemoteReferenceConfig.from_dict(section.get("remote"), prof.source, "reference.remote")
    return None, (remote if remote.enabled else None)


def _check_foxglove(fg, path: str) -> None:
    if fg is None:
        return
    if not isinstance(fg, dict):
        raise ConfigError(path, "telemetry.foxglove", "expected a mapping {enabled, host, port}")
    for k in fg:
        if k not in _FOXGLOVE:
            raise ConfigError(path, f"telemetry.foxglove.{k}", unknown_key(k, _FOXGLOVE))
    if not isinstance(fg.get("enabled", False), bool):
        raise ConfigError(
            path, "telemetry.foxglove.enabled", f"expected true or false, got {fg['enabled']!r}"
        )
    host = fg.get("host", "127.0.0.1")
    if not isinstance(host, str) or not host:
        raise ConfigError(path, "telemetry.foxglove.host", f"expected an address, got {host!r}")
    port = fg.get("port", 8765)
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError(
            path, "telemetry.foxglove.port", f"expected a TCP port 0..65535 (0: any free), got {port!r}"
        )
