"""The model-free part of a profile (Table 1 of the paper as data): everything a controller
may know. Nothing here refers to a plant; controllers are built from a `ControlSpec` alone.

State units: x_j = scale_j · (signal − offset_j). Gains act in these units: for
u_0 = −½(k_0 + ε_0 χ̂_0) z_1, k_0 is (unit of x_2) per (unit of x_1), and so on down
the chain; the real inputs are in the command's physical unit (V).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

REF = "reference"


@dataclass(frozen=True)
class Kind:
    """One row group of Table 1."""

    n: int
    #: desired value of each state: REF (x_d or ẋ_d), an int v (Sat(u_v), a chained
    #: virtual control) or a float constant
    desired: tuple
    #: indices v of the real inputs u_v
    real: tuple
    states: str


KINDS: dict[str, Kind] = {
    "universal_motor": Kind(
        3, (REF, REF, 1), (2,), "x1 = θ or x_L, x2 = ω or ẋ_L, x3 = i (x3d = u1); u2 = V"
    ),
    "pmsm_linear": Kind(
        4,
        (REF, REF, 1, 0.0),
        (2, 3),
        "x1 = x_L, x2 = ẋ_L, x3 = i_q (x3d = u1), x4 = i_d (x4d = 0); u2 = u_q, u3 = u_d",
    ),
    "pmsm_rotary": Kind(
        4,
        (REF, REF, 1, 0.0),
        (2, 3),
        "x1 = θ, x2 = ω, x3 = i_q (x3d = u1), x4 = i_d (x4d = 0); u2 = u_q, u3 = u_d",
    ),
    "hda_cylinder": Kind(3, (REF, REF, 1), (2,), "x1 = x_L, x2 = ẋ_L, x3 = P_l (x3d = u1); u2 = valve u"),
    "hda_motor_valve": Kind(
        4, (REF, REF, 1, 2), (3,), "x1 = θ, x2 = ω, x3 = P_l (x3d = u1), x4 = W·x_v (x4d = u2); u3 = valve u"
    ),
    "pda": Kind(3, (REF, REF, 1), (2,), "x1 = x_L, x2 = ẋ_L, x3 = ẍ_L (x3d = u1); u2 = valve u"),
    "pda_valve": Kind(
        4,
        (REF, REF, 1, 2),
        (3,),
        "x1 = x_L, x2 = ẋ_L, x3 = ẍ_L (x3d = u1), x4 = W·x_v (x4d = u2); u3 = valve u",
    ),
}


@dataclass(frozen=True)
class SignalMap:
    """How a state is computed from measured signals.

    kind: "direct" (one signal), "difference" (a − b, e.g. P_l = p_a − p_b), or
    "park_d"/"park_q" (amplitude-invariant Park transform of phase currents a, b with
    c = −a − b, at the electrical angle)."""

    kind: str
    sources: tuple[str, ...]


@dataclass(frozen=True)
class StateSpec:
    name: str
    unit: str
    signal: SignalMap
    scale: float
    offset: float
    desired: Any  # REF, int or float (see Kind.desired)
    #: the profile left the scale to `grc-hil advise` (`scale: auto` or no scale): 1 meanwhile
    auto: bool = False
    #: an outer integral layer on this state (j ≥ 3), or None (README "Readings of the paper")
    integral: IntegralLayer | None = None


@dataclass(frozen=True)
class IntegralLayer:
    """An integral layer outside subsystem j (j ≥ 3), in the form of the paper's subsystem
    1-2 pair (eqs. 20–22): the integral of x_j's error plays x_1, x_j plays x_2.

        z_I = C·∫(x_j − x_jd) dt,   u_I = −½(k_I + ε_I χ̂_I) z_I,
        z_j = x_j − x_jd − Sat_I(u_I),   u_{j−1} = −½(k + ε χ̂) z_j − z_I,

    with χ̂_I by eq. 22 on z_I. `scale` is C [1/s], the integral's time scale (the unit of
    z_I is x_j's unit times 1/C seconds), so the layer's bandwidth is ½k_I·C; `law` the
    limits and gains of u_I (in x_j's unit), declared as the profile's control `ui<j>`."""

    scale: float
    law: ControlLaw
    #: the profile's name of the layer's control (`ui4`)
    key: str


@dataclass(frozen=True)
class ControlLaw:
    """Limits and gains of one control signal u_v (eqs. 19, 21, 22).

    u_min/u_max are the limits of u_v itself. A real input may have a `neutral`: the
    physical command at u_v = 0 (5 V for a 0–10 V proportional valve); the command written
    is neutral + u_v, so the profile's physical limits [u_min + neutral, u_max + neutral]
    and the controller's centred ones are the same bounds."""

    v: int
    u_min: float
    u_max: float
    k: float
    eps: float
    gamma: float
    delta: float
    chi_hat0: float
    unit: str
    command: str | None  # the command signal name when u_v is a real input
    safe: float | None  # physical command
    neutral: float = 0.0


@dataclass(frozen=True)
class ControlSpec:
    """Everything a controller may know: measurements, references, limits, gains, rate."""

    kind: str
    rate_hz: float
    states: tuple[StateSpec, ...]
    controls: tuple[ControlLaw, ...]
    real_inputs: tuple[int, ...]
    error_state: int  # index of the state whose error the metrics report
    #: the paper's literal form (README "Readings of the paper"): u_0 unsaturated (eq. 19's
    #: s_10 = 1, s_20 = 0) and, for the PDA rows, x_3d = ẍ_d as Table 1 writes
    literal: bool = False
    #: index of the first state a device closes itself (its current or spool loop), or
    #: None: GRC then runs the layers before it and its last u is the device's set-point
    closed_by_device: int | None = None

    @property
    def n(self) -> int:
        return len(self.states)

    def command_of(self, v: int) -> str:
        """The command signal of real input u_v (every real input has one)."""
        c = self.controls[v].command
        if c is None:
            raise ValueError(f"u{v} is not a real input")
        return c

    @property
    def commands(self) -> tuple[str, ...]:
        return tuple(self.command_of(v) for v in self.real_inputs)

    @property
    def command_limits(self) -> tuple[tuple[float, float], ...]:
        """Physical limits of the commands (neutral included)."""
        return tuple(
            (
                self.controls[v].u_min + self.controls[v].neutral,
                self.controls[v].u_max + self.controls[v].neutral,
            )
            for v in self.real_inputs
        )

    @property
    def command_neutral(self) -> tuple[float, ...]:
        return tuple(self.controls[v].neutral for v in self.real_inputs)

    @property
    def safe_command(self) -> dict[str, float]:
        return {self.command_of(v): _safe(self.controls[v]) for v in self.real_inputs}

    @property
    def signals_used(self) -> tuple[str, ...]:
        seen: list[str] = []
        for s in self.states:
            for name in s.signal.sources:
                if name not in seen:
                    seen.append(name)
        return tuple(seen)


def _safe(c: ControlLaw) -> float:
    if c.safe is None:
        raise ValueError(f"u{c.v} has no safe command")
    return c.safe
