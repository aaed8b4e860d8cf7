"""One axis as the loop sees it: its ports (bus, state mapping, controller, reference,
limits, safe command) and its loop-side runtime state; the last command limiter."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from grc_hil.errors import ConfigError
from grc_hil.inputs.trajectory import Reference, Start
from grc_hil.runtime.safety import Agreement, AxisSafety, Bounds, Fault, SafetyConfig


class ControllerLike(Protocol):
    def update(self, x: Sequence[float], ref: tuple[float, float, float]) -> Sequence[float]: ...
    def reset(self) -> None: ...
    def snapshot(self) -> tuple:
        """Immutable copy of the internals for the cycle's record (Controller.snapshot)."""
        ...


@dataclass
class AxisPorts:
    """Everything the loop needs of one axis; the daemon fills it from a profile + bus spec.

    state(samples) → x builds the controller's state vector from the latest samples;
    reference(t) → (x_d, ẋ_d, ẍ_d) with t the control time since the axis entered RUNNING;
    controller.update(x, ref) → one value per `commands`, in order; controller.reset();
    u_min/u_max per command (the profile's limits, enforced again before every write);
    safe: the profile's safe command for every command name; max_age: signal → seconds.
    """

    name: str
    bus: Any
    state: Callable[[Mapping[str, Any]], Sequence[float]]
    controller: ControllerLike
    reference: Callable[[float], tuple[float, float, float]]
    commands: Sequence[str]
    u_min: Sequence[float]
    u_max: Sequence[float]
    safe: Mapping[str, float]
    max_age: Mapping[str, float]
    group: str | None = None
    autostart: bool = True
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    diagnostics: bool = True  # include controller.snapshot() in cycle records
    spec: Any = None  # the ControlSpec, when known: names the numbers of the records
    #: the controller's integral layers (Controller.integral_layers), which its snapshot() appends
    integral_layers: tuple[tuple[str, float, float], ...] = ()
    source: str = ""  # where it came from, for error messages
    #: the profile's plausibility (grc_hil.config.profile.Plausibility and the signals'
    #: bounds), or None: nothing checked beyond max age and finiteness
    plausibility: Any = None
    signals: Mapping[str, Any] | None = None
    #: how the axis enters a planned program on each entry to RUNNING (inputs.trajectory.Start),
    #: or None: `reference` as it is, from t = 0
    start: Start | None = None

    def __post_init__(self):
        src = self.source or f"axis {self.name}"
        self.commands = tuple(self.commands)
        if not self.commands:
            raise ConfigError(src, "commands", "an axis needs at least one command")
        if len(self.u_min) != len(self.commands) or len(self.u_max) != len(self.commands):
            raise ConfigError(
                src,
                "limits",
                f"{len(self.commands)} commands but {len(self.u_min)} u_min and {len(self.u_max)} u_max",
            )
        self.u_min = tuple(float(v) for v in self.u_min)
        self.u_max = tuple(float(v) for v in self.u_max)
        for c, lo, hi in zip(self.commands, self.u_min, self.u_max):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ConfigError(src, f"limits.{c}", f"need finite u_min < u_max, got [{lo}, {hi}]")
        for c, lo, hi in zip(self.commands, self.u_min, self.u_max):
            if c not in self.safe:
                raise ConfigError(src, f"safe.{c}", "no safe command given")
            v = self.safe[c]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(src, f"safe.{c}", f"{v!r} is not within [{lo}, {hi}]")
        extra = set(self.safe) - set(self.commands)
        if extra:
            raise ConfigError(src, "safe", f"not commands of this axis: {', '.join(sorted(extra))}")
        if not self.max_age:
            raise ConfigError(src, "signals", "no signals with a max age: freshness cannot be checked")
        for s, a in self.max_age.items():
            if not (isinstance(a, (int, float)) and a > 0 and math.isfinite(a)):
                raise ConfigError(src, f"signals.{s}.max_age", f"must be > 0 s, got {a!r}")


def axis_from_profile(
    profile,
    bus,
    *,
    name: str | None = None,
    controller: str = "grc",
    tuning: dict | None = None,
    reference=None,
    group: str | None = None,
    autostart: bool = True,
    safety: SafetyConfig | None = None,
    diagnostics: bool = True,
) -> AxisPorts:
    """AxisPorts from a loaded profile (grc_hil.config.profile.Profile) and an open controller-side
    bus: the profile's state mapping, controller, reference, limits, safe command and
    per-signal max ages. `reference` overrides the profile's (an object with
    `sample(t)` or a callable t → (x_d, ẋ_d, ẍ_d))."""
    from grc_hil.control import make_controller
    from grc_hil.control.mapping import StateMap

    spec = profile.control
    smap = StateMap(spec)
    law = make_controller(
        controller,
        spec,
        tuning if tuning is not None else dict(profile.tuning.get(controller, {})),
        source=profile.source,
    )
    ctl: ControllerLike = law
    if any(spec.command_neutral):  # limits below are physical: neutral + centred u
        from grc_hil.control.mapping import Neutral

        ctl = Neutral(ctl, spec.command_neutral)
    ref = reference if reference is not None else profile.reference
    ref_fn = ref.sample if hasattr(ref, "sample") else ref
    start = None
    if isinstance(ref, Reference) and ref.start == "measured":
        start = Start(ref, spec.error_state)
    max_age = {}
    for sig in spec.signals_used:
        if sig not in profile.signals:
            raise ConfigError(profile.source, f"signals.{sig}", "used by a state but not declared")
        max_age[sig] = profile.signals[sig].max_age_s
    carried = bus.command_names()
    missing = [c for c in spec.commands if carried is not None and c not in carried]
    if missing:
        raise ConfigError(
            profile.source,
            "controls",
            f"the bus's device description carries no command {missing} (it has {sorted(carried or ())})",
        )
    # the driver may skip decoding what this axis never looks at
    bus.select_signals({*spec.signals_used, *profile.signals})
    return AxisPorts(
        name=name or profile.name,
        bus=bus,
        state=smap.sample_states,
        controller=ctl,
        reference=ref_fn,
        commands=spec.commands,
        u_min=[lo for lo, _ in spec.command_limits],
        u_max=[hi for _, hi in spec.command_limits],
        safe=spec.safe_command,
        max_age=max_age,
        group=group,
        autostart=autostart,
        safety=safety or SafetyConfig(),
        diagnostics=diagnostics,
        spec=spec,
        integral_layers=law.integral_layers,
        source=profile.source,
        plausibility=profile.plausibility,
        signals=profile.signals,
        start=start,
    )


def _plausibility(p: AxisPorts):
    """(Bounds, Agreements, reject streak) of an axis from its profile's declarations."""
    bounds = []
    for name, sig in (p.signals or {}).items():
        lo, hi, rate = sig.lo, sig.hi, sig.max_rate
        if lo is None and hi is None and rate is None:
            continue
        bounds.append(Bounds(name, -math.inf if lo is None else lo, math.inf if hi is None else hi, rate))
    pl = p.plausibility
    agreements = (
        [Agreement(a.position, a.velocity, a.tolerance, a.window_s) for a in pl.position_velocity]
        if pl
        else []
    )
    return bounds, agreements, (pl.reject_streak if pl else 3)


def limit(
    u: Sequence[float], u_min: Sequence[float], u_max: Sequence[float], safe: Sequence[float]
) -> tuple[list[float], int, int]:
    """Confine u to [u_min, u_max] (the hard clip of eq. 19); a non-finite element becomes the
    safe command. Returns (values, number clipped, number non-finite)."""
    out = [0.0] * len(u_min)
    clipped, bad = limit_into(u, u_min, u_max, safe, out)
    return out, clipped, bad


def limit_into(
    u: Sequence[float],
    u_min: Sequence[float],
    u_max: Sequence[float],
    safe: Sequence[float],
    out: list[float],
) -> tuple[int, int]:
    """`limit` into a preallocated ``out`` (the loop's per-axis command list); returns
    (number clipped, number non-finite)."""
    clipped = bad = 0
    for j in range(len(out)):
        v = u[j]
        if v.__class__ is not float:
            try:
                v = float(v)
            except (TypeError, ValueError):
                v = math.nan
        if v - v != 0.0:  # not finite (NaN and ±inf give NaN)
            bad += 1
            v = safe[j]
        elif v > u_max[j]:
            clipped += 1
            v = u_max[j]
        elif v < u_min[j]:
            clipped += 1
            v = u_min[j]
        out[j] = v
    return clipped, bad


class AxisRuntime:
    """Loop-side runtime state of one axis.

    ``u`` (the limited commands, in command order) and ``cmd`` (command name → value, what
    goes to ``Bus.write``) are preallocated and refilled every cycle: copy what you keep.
    """

    __slots__ = (
        "bus",
        "clipped",
        "cmd",
        "controller",
        "k_run",
        "n_commands",
        "names",
        "nonfinite",
        "p",
        "read_error",
        "ref",
        "reference",
        "safe",
        "safe_cmd",
        "safety",
        "samples",
        "state_of",
        "u",
        "u_max",
        "u_min",
        "u_raw",
        "verdict",
        "write_errors",
        "x",
    )

    def __init__(self, p: AxisPorts):
        self.p = p
        bounds, agreements, streak = _plausibility(p)
        self.safety = AxisSafety(
            p.name,
            p.max_age,
            p.safety,
            p.group,
            p.autostart,
            bounds=bounds,
            agreements=agreements,
            reject_streak=streak,
        )
        self.names = p.commands
        self.n_commands = len(p.commands)
        # the ports the cycle calls, one attribute away
        self.bus = p.bus
        self.state_of = p.state
        self.reference = p.reference
        self.controller = p.controller
        self.u_min = p.u_min
        self.u_max = p.u_max
        self.safe = tuple(float(p.safe[c]) for c in p.commands)
        self.safe_cmd = dict(zip(p.commands, self.safe))
        self.k_run = 0
        self.samples: Mapping = {}
        self.x: Sequence[float] | None = None
        self.ref: tuple[float, float, float] | None = None
        self.u_raw: Sequence[float] | None = None
        self.u = list(self.safe)
        self.cmd = dict(self.safe_cmd)
        self.read_error: str | None = None
        self.write_errors = 0
        self.clipped = 0
        self.nonfinite = 0
        self.verdict: Fault | None = None
