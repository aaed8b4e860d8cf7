"""Actuator profiles: Table 1 of the paper as data, loaded and validated with clear errors.

A profile YAML has a model-free part, which becomes a frozen `ControlSpec` (states with
units and scaling, the signal feeding each state, limits and gains per subsystem, loop
rate, safe command), and a separate `plant:` section that only the emulator reads.
Controllers are built from a ControlSpec alone (see grc_hil/control/__init__.py), so
they cannot reach the plant parameters: the object they get has no path to them.

State units: x_j = scale_j · (signal − offset_j). Gains act in these units: for
u_0 = −½(k_0 + ε_0 χ̂_0) z_1, k_0 is (unit of x_2) per (unit of x_1), and so on down
the chain; the real inputs are in the command's physical unit (V).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from grc_hil.control.spec import KINDS, ControlLaw, ControlSpec, IntegralLayer, SignalMap, StateSpec
from grc_hil.data import data_dir
from grc_hil.errors import ConfigError, did_you_mean
from grc_hil.files import Loader, load_yaml  # noqa: F401 (re-exported)
from grc_hil.files import read_yaml as _read_yaml
from grc_hil.inputs.trajectory import Reference, build_reference
from grc_hil.units import to_si

MAX_RATE_HZ = 10_000.0  # a cycle of 100 µs: the most the loop (Python, one thread) can meaningfully run
MAX_MAGNITUDE = 1e9  # any other number in a profile (limits, gains, offsets)
SCALE_RANGE = (1e-9, 1e9)  # |scale| of a state
MAX_AGE_MS = 60_000.0


@dataclass(frozen=True)
class SignalSpec:
    unit: str
    max_age_s: float
    #: physical bounds and the largest rate of change (unit/s) a real sample can have;
    #: None: not checked (grc_hil.runtime.safety's `implausible` trigger)
    lo: float | None = None
    hi: float | None = None
    max_rate: float | None = None


@dataclass(frozen=True)
class PositionVelocity:
    """A position that must agree with its integrated velocity: over every `window_s`,
    |Δposition − ∫velocity dt| ≤ `tolerance` (the position's unit)."""

    position: str
    velocity: str
    tolerance: float
    window_s: float


@dataclass(frozen=True)
class Plausibility:
    """`plausibility:` of a profile: `reject_streak` implausible samples in a row fault the
    axis; each `position_velocity` pair is checked for agreement."""

    reject_streak: int = 3
    position_velocity: tuple[PositionVelocity, ...] = ()


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    source: str
    control: ControlSpec
    signals: MappingProxyType
    reference: Reference
    reference_section: MappingProxyType
    tuning: MappingProxyType  # controller name → its tuning (baselines)
    bus: Any
    plant: MappingProxyType = field(repr=False)  # emulator only
    text: str = field(default="", repr=False)
    plausibility: Plausibility = field(default_factory=Plausibility)


# --- validation helpers -----------------------------------------------------------------


class _V:
    def __init__(self, source: str):
        self.source = source

    def err(self, path, msg):
        raise ConfigError(self.source, path, msg)

    def mapping(self, d, path, required=(), optional=()):
        if not isinstance(d, dict):
            self.err(path, f"expected a mapping, got {type(d).__name__}")
        for k in required:
            if k not in d:
                self.err(f"{path}.{k}" if path else k, "missing required key")
        allowed = set(required) | set(optional)
        for k in d:
            if k not in allowed:
                hint = f"; expected one of {sorted(allowed)}{did_you_mean(k, allowed)}" if allowed else ""
                self.err(f"{path}.{k}" if path else str(k), f"unknown key{hint}")
        return d

    def num(self, d, key, path, default=None, minimum=None, positive=False, maximum=MAX_MAGNITUDE):
        p = f"{path}.{key}" if path else key
        if key not in d:
            if default is None:
                self.err(p, "missing required key")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.err(p, f"expected a number, got {type(v).__name__} {v!r}")
        if isinstance(v, int) and abs(v) > 2**63:
            self.err(p, "number out of range")
        if not math.isfinite(v):
            self.err(p, f"must be finite, got {v!r}")
        if positive and not v > 0:
            self.err(p, f"must be > 0, got {v!r}")
        if minimum is not None and v < minimum:
            self.err(p, f"must be ≥ {minimum}, got {v!r}")
        if abs(v) > maximum:
            self.err(p, f"must be within ±{maximum:g}, got {v!r}")
        return float(v)

    def text(self, d, key, path, default=None):
        p = f"{path}.{key}" if path else key
        if key not in d:
            if default is None:
                self.err(p, "missing required key")
            return default
        v = d[key]
        if not isinstance(v, str) or not v:
            self.err(p, f"expected a non-empty string, got {v!r}")
        return v


def _reference_file(v: _V, section: dict) -> tuple[dict, str]:
    """`reference: {kind: file, path: traj.yaml}`: the trajectory from a separate file
    (relative to the profile), so several profiles can share one. Returns (section, file)."""
    v.mapping(
        section,
        "reference",
        required=("kind", "path"),
        optional=("error_state", "limits", "remote", "joystick", "start"),
    )
    path = section["path"]
    if not isinstance(path, str) or not path:
        v.err("reference.path", "expected the trajectory file's path")
    full = path if os.path.isabs(path) else os.path.join(os.path.dirname(os.path.abspath(v.source)), path)
    _, raw = read_yaml(full)
    if isinstance(raw, dict) and set(raw) == {"reference"}:
        raw = raw["reference"]
    if not isinstance(raw, dict) or raw.get("kind") == "file":
        raise ConfigError(
            full, "", "expected one reference mapping (quintic, via_points, trapezoid or velocity)"
        )
    if "start" in section:  # how the axis enters it is the profile's to say
        raw = {**raw, "start": section["start"]}
    return raw, full


_TOP_REQUIRED = ("name", "kind", "rate_hz", "signals", "states", "controls", "reference")
_TOP_OPTIONAL = (
    "description",
    "motion",
    "controllers",
    "bus",
    "plant",
    "literal",
    "plausibility",
    "closed_by_device",
)


def _signal_map(v: _V, raw, path, signals) -> SignalMap:
    if raw is None:
        v.err(path, "state is mapped to no signal")
    if isinstance(raw, str):
        m = SignalMap("direct", (raw,))
    elif isinstance(raw, dict) and "difference" in raw:
        v.mapping(raw, path, required=("difference",))
        pair = raw["difference"]
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(s, str) for s in pair)):
            v.err(f"{path}.difference", "expected two signal names [a, b] (state = a − b)")
        m = SignalMap("difference", tuple(pair))
    elif isinstance(raw, dict) and "park" in raw:
        v.mapping(raw, path, required=("park", "a", "b", "angle"))
        axis = raw["park"]
        if axis not in ("d", "q"):
            v.err(f"{path}.park", f"expected 'd' or 'q', got {axis!r}")
        names = tuple(raw[k] for k in ("a", "b", "angle"))
        for k, s in zip(("a", "b", "angle"), names):
            if not isinstance(s, str):
                v.err(f"{path}.{k}", f"expected a signal name, got {s!r}")
        m = SignalMap(f"park_{axis}", names)
    else:
        v.err(path, "expected a signal name, {difference: [a, b]} or {park: d|q, a, b, angle}")
    for s in m.sources:
        if s not in signals:
            v.err(path, f"signal {s!r} is not declared under 'signals' (declared: {sorted(signals)})")
    return m


#: node, axis and profile names: one segment of a Zenoh key and of an MCAP topic
#: (grc/<node>/<axis>/...; a sim's axis is its profile), the rule the Zenoh publisher holds
#: them to (grc_hil.telemetry.zenoh.check_name)
NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
PLAIN_NAME = "a plain name (letters, digits, '_', '-' or '.'; a segment of grc/<node>/<axis>/...)"


def parse_profile(raw: Any, source: str, text: str = "") -> Profile:
    v = _V(source)
    v.mapping(raw, "", required=_TOP_REQUIRED, optional=_TOP_OPTIONAL)
    name = v.text(raw, "name", "")
    if NAME_RE.match(name) is None:
        v.err("name", f"expected {PLAIN_NAME}, got {name!r}")
    kind_name = raw["kind"]
    if kind_name not in KINDS:
        v.err("kind", f"unknown actuator kind {kind_name!r}; expected one of {sorted(KINDS)}")
    kind = KINDS[kind_name]
    # layers closed by the device (a drive's current loop, a valve's spool loop): GRC runs
    # layers 1..j−1 and its u_{j−2} is the device's set-point for x_j
    closed = raw.get("closed_by_device")
    if closed is not None:
        ok = [f"x{j}" for j in range(3, kind.n + 1)]
        if closed not in ok:
            v.err(
                "closed_by_device",
                f"expected one of {ok} (the first state the device closes), got {closed!r}",
            )
        j = int(closed[1:])
        kind = dataclasses.replace(kind, n=j - 1, desired=kind.desired[: j - 1], real=(j - 2,))
    rate = v.num(raw, "rate_hz", "", positive=True, maximum=MAX_RATE_HZ)

    # measured signals
    sig_raw = raw["signals"]
    v.mapping(sig_raw, "signals", optional=tuple(sig_raw) if isinstance(sig_raw, dict) else ())
    if not sig_raw:
        v.err("signals", "declare at least one measured signal")
    signals = {}
    for sname, sdef in sig_raw.items():
        p = f"signals.{sname}"
        v.mapping(sdef, p, required=("unit", "max_age_ms"), optional=("min", "max", "max_rate"))
        lo = v.num(sdef, "min", p) if "min" in sdef else None
        hi = v.num(sdef, "max", p) if "max" in sdef else None
        if lo is not None and hi is not None and not lo < hi:
            v.err(p, f"min ({lo:g}) must be < max ({hi:g})")
        signals[sname] = SignalSpec(
            v.text(sdef, "unit", p),
            v.num(sdef, "max_age_ms", p, positive=True, maximum=MAX_AGE_MS) / 1000.0,
            lo,
            hi,
            v.num(sdef, "max_rate", p, positive=True) if "max_rate" in sdef else None,
        )

    # states x1..xn
    st_raw = raw["states"]
    want = [f"x{j}" for j in range(1, kind.n + 1)]
    v.mapping(st_raw, "states", required=want)
    states = []
    for j, key in enumerate(want):
        p = f"states.{key}"
        sd = st_raw[key]
        v.mapping(sd, p, required=("name", "unit", "signal"), optional=("scale", "offset", "integral"))
        if "integral" in sd and j < 2:
            v.err(
                f"{p}.integral",
                "an integral layer goes on x3 or after (x1 and x2 are the paper's own 1-2 pair)",
            )
        auto = sd.get("scale", "auto") == "auto"
        scale = 1.0 if auto else v.num(sd, "scale", p, maximum=SCALE_RANGE[1])
        if not abs(scale) >= SCALE_RANGE[0]:
            v.err(
                f"{p}.scale", f"|scale| must be within {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}, got {scale!r}"
            )
        states.append(
            StateSpec(
                v.text(sd, "name", p),
                v.text(sd, "unit", p),
                _signal_map(v, sd.get("signal"), f"{p}.signal", signals),
                scale,
                v.num(sd, "offset", p, default=0.0),
                kind.desired[j],
                auto,
            )
        )

    _check_states(v, states, signals)

    # controls u0..u_{n-1}
    ct_raw = raw["controls"]
    wantu = [f"u{i}" for i in range(kind.n)]
    # an integral layer on x_j has its own control entry ui<j> (grc_hil.control.spec.IntegralLayer)
    wanti = [f"ui{j}" for j, key in enumerate(want, 1) if "integral" in st_raw[key]]
    if isinstance(ct_raw, dict):
        for key in ct_raw:
            if isinstance(key, str) and key.startswith("ui") and key not in wanti:
                v.err(
                    f"controls.{key}",
                    f"no state declares this integral layer (an integral layer ui<j> needs "
                    f"`integral: C` on x<j>; declared: {wanti or 'none'})",
                )
    v.mapping(ct_raw, "controls", required=wantu + wanti)
    controls = [
        _control_law(v, ct_raw[key], f"controls.{key}", i, i in kind.real) for i, key in enumerate(wantu)
    ]
    for key in wanti:
        j = int(key[2:]) - 1
        sp = f"states.x{j + 1}.integral"
        c = v.num(st_raw[f"x{j + 1}"], "integral", f"states.x{j + 1}", positive=True)
        if not c <= MAX_RATE_HZ:
            v.err(sp, f"the integral's time scale C must be within 0..{MAX_RATE_HZ:g} 1/s, got {c!r}")
        law = _control_law(v, ct_raw[key], f"controls.{key}", j, False)
        states[j] = dataclasses.replace(states[j], integral=IntegralLayer(c, law, key))
    names = [c.command for c in controls if c.command]
    if len(set(names)) != len(names):
        v.err("controls", f"two real inputs write the same command: {names}")

    # reference
    ref_raw = raw["reference"]
    if not isinstance(ref_raw, dict):
        v.err("reference", "expected a mapping")
    err_key = ref_raw.get("error_state", "x1")
    if err_key not in want[:2]:
        v.err("reference.error_state", f"expected 'x1' or 'x2', got {err_key!r}")
    if ref_raw.get("kind") == "file":
        reference = build_reference(*_reference_file(v, ref_raw))
    else:
        reference = build_reference(ref_raw, source)

    # baseline tunings: one mapping per controller name, checked by the controller itself
    tuning = raw.get("controllers", {}) or {}
    v.mapping(tuning, "controllers", optional=tuple(tuning) if isinstance(tuning, dict) else ())
    known = ("pid", "mfac", "bsmc", "tuning_reference")  # GRC's gains are in `controls`
    for cname, t in tuning.items():
        if cname not in known:
            v.err(f"controllers.{cname}", f"unknown controller; expected one of {list(known)}")
        if not isinstance(t, dict):
            v.err(f"controllers.{cname}", "expected a mapping of tuning values")

    plant = raw.get("plant", {}) or {}
    if not isinstance(plant, dict):
        v.err("plant", "expected a mapping")

    literal = raw.get("literal", False)
    if not isinstance(literal, bool):
        v.err("literal", f"expected true or false, got {literal!r}")
    plausibility = _plausibility(v, raw.get("plausibility"), signals)

    spec = ControlSpec(
        kind_name,
        rate,
        tuple(states),
        tuple(controls),
        kind.real,
        want.index(err_key),
        literal,
        None if closed is None else int(closed[1:]) - 1,
    )
    return Profile(
        name=name,
        description=str(raw.get("description", "")),
        source=source,
        control=spec,
        signals=MappingProxyType(signals),
        reference=reference,
        reference_section=MappingProxyType(dict(ref_raw)),
        tuning=MappingProxyType({k: MappingProxyType(dict(t)) for k, t in tuning.items()}),
        bus=raw.get("bus"),
        plant=MappingProxyType(plant),
        text=text,
        plausibility=plausibility,
    )


def _control_law(v: _V, cd, p: str, i: int, real: bool) -> ControlLaw:
    """One control entry u_i (or an integral layer's ui<j>): limits and gains (eqs. 19, 21, 22)."""
    req: tuple[str, ...] = ("u_min", "u_max", "k", "eps", "gamma", "delta", "unit")
    req += ("command", "safe") if real else ()
    v.mapping(cd, p, required=req, optional=("chi_hat0",) + (("neutral",) if real else ()))
    u_min, u_max = v.num(cd, "u_min", p), v.num(cd, "u_max", p)
    if not u_min < u_max:
        v.err(p, f"u_min ({u_min:g}) must be < u_max ({u_max:g})")
    gains = {g: v.num(cd, g, p, positive=True) for g in ("k", "eps", "gamma", "delta")}
    safe = command = None
    neutral = 0.0
    if real:
        command = v.text(cd, "command", p)
        safe = v.num(cd, "safe", p)
        if not u_min <= safe <= u_max:
            v.err(f"{p}.safe", f"safe command {safe:g} is outside [{u_min:g}, {u_max:g}]")
        neutral = v.num(cd, "neutral", p, default=0.0)
        if not u_min < neutral < u_max:
            v.err(f"{p}.neutral", f"neutral {neutral:g} is not inside ({u_min:g}, {u_max:g})")
    # stored centred on the neutral: what the controller's u_v is clipped to
    return ControlLaw(
        i,
        u_min - neutral,
        u_max - neutral,
        gains["k"],
        gains["eps"],
        gains["gamma"],
        gains["delta"],
        v.num(cd, "chi_hat0", p, default=0.0, minimum=0.0),
        v.text(cd, "unit", p),
        command,
        safe,
        neutral,
    )


def _plausibility(v: _V, raw, signals) -> Plausibility:
    """`plausibility: {reject_streak: N, position_velocity: {position, velocity, tolerance,
    window_ms}}` (or a list of such pairs)."""
    if raw is None:
        return Plausibility()
    v.mapping(raw, "plausibility", optional=("reject_streak", "position_velocity"))
    streak = raw.get("reject_streak", 3)
    if isinstance(streak, bool) or not isinstance(streak, int) or not 1 <= streak <= 10_000:
        v.err("plausibility.reject_streak", f"expected an integer 1..10000, got {streak!r}")
    pairs = raw.get("position_velocity") or []
    if isinstance(pairs, dict):
        pairs = [pairs]
    if not isinstance(pairs, list):
        v.err("plausibility.position_velocity", "expected a mapping or a list of mappings")
    out = []
    for i, pv in enumerate(pairs):
        p = f"plausibility.position_velocity[{i}]"
        v.mapping(pv, p, required=("position", "velocity", "tolerance", "window_ms"))
        for k in ("position", "velocity"):
            if pv[k] not in signals:
                v.err(f"{p}.{k}", f"signal {pv[k]!r} is not declared under 'signals'")
        out.append(
            PositionVelocity(
                pv["position"],
                pv["velocity"],
                v.num(pv, "tolerance", p, positive=True),
                v.num(pv, "window_ms", p, positive=True, maximum=MAX_AGE_MS) / 1000.0,
            )
        )
    return Plausibility(streak, tuple(out))


PROFILE_DIR = data_dir("profiles")


def resolve(path_or_name: str) -> str:
    """A profile path, or the name of a shipped profile (`pmsm_linear_eda`)."""
    if os.path.exists(path_or_name):
        return path_or_name
    cand = os.path.join(PROFILE_DIR, path_or_name + ("" if path_or_name.endswith(".yaml") else ".yaml"))
    if os.path.exists(cand):
        return cand
    names = [os.path.basename(p)[: -len(".yaml")] for p in shipped_profiles()]
    stem = os.path.basename(path_or_name)
    stem = stem[: -len(".yaml")] if stem.endswith(".yaml") else stem
    raise ConfigError(
        path_or_name,
        "",
        f"no such profile file (nor a shipped profile of that name){did_you_mean(stem, names)}",
    )


def read_yaml(path: str):
    """(text, parsed) of a YAML file (grc_hil.files: regular file, size, UTF-8, depth, numbers)."""
    return _read_yaml(path)


def _check_states(v, states, signals) -> None:
    """State names key the logged vectors (`x.theta`), so they are unique; x2 is in x1's
    unit per second, as z2 = x2 − ẋ_d − Sat(u0) takes ẋ_d in it (README, the control law),
    checked where both come from one signal each in units the SI table knows."""
    first: dict[str, int] = {}
    for j, st in enumerate(states, 1):
        if st.name in first:
            v.err(
                f"states.x{j}.name",
                f"{st.name!r} is the name of x{first[st.name]} too (a state's name keys its "
                "values in the logs and telemetry)",
            )
        first[st.name] = j
    x1, x2 = states[0], states[1]
    if x1.signal.kind != "direct" or x2.signal.kind != "direct":
        return
    (u1, f1, k1), (u2, f2, k2) = (to_si(signals[st.signal.sources[0]].unit) for st in (x1, x2))
    if not (k1 and k2 and u2 == f"{u1}/s"):
        return
    want = x1.scale * f2 / f1
    if not math.isclose(x2.scale, want, rel_tol=1e-6):
        auto = " (scale: auto is 1; run `grc-hil advise`)" if x1.auto or x2.auto else ""
        v.err(
            "states.x2.scale",
            f"x2 must be in x1's unit per second (z2 = x2 − ẋ_d − Sat(u0) takes ẋ_d in it): "
            f"with x1 = {x1.scale:g} · {x1.signal.sources[0]} [{signals[x1.signal.sources[0]].unit}], "
            f"x2 = {want:g} · {x2.signal.sources[0]} [{signals[x2.signal.sources[0]].unit}], "
            f"got {x2.scale:g}{auto}",
        )


def load_profile(path_or_name: str) -> Profile:
    path = resolve(path_or_name)
    text, raw = read_yaml(path)
    return parse_profile(raw, path, text)


def shipped_profiles() -> list[str]:
    return sorted(os.path.join(PROFILE_DIR, f) for f in os.listdir(PROFILE_DIR) if f.endswith(".yaml"))
