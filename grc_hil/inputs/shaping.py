"""Joystick shaping: pure math (no I/O, no clocks; the caller passes t).

Pipeline per cycle, for the selected axis value x ∈ [-1, 1]:

  1. mapping      x ← −x if inverted
  2. dead band    y = 0 for |x| ≤ d, else sign(x)·(|x| − d)/(1 − d)   (continuous at |x| = d,
                  reaches ±1 at full stroke)
  3. expo         y ← (1 − e)·y + e·y³                                 (e ∈ [0, 1]: fine control
                  near neutral, same full-scale value)
  4. scaling      v* = v_max·y
  5. deadman      v* = 0 and disarm if: no input yet, stale input (older than deadman),
                  an error / not-available status, an invalid value (NaN, out of range),
                  or the enable button released; re-arm only once the stick is back in
                  the dead band (no lurch when the enable button is pressed while deflected)
  6. rate limit   ẍ_d = clip((v* − ẋ_d)/Δt, −a_max, a_max);  ẋ_d ← ẋ_d + ẍ_d·Δt
  7. position     x_d ← x_d + ẋ_d·Δt + ½·ẍ_d·Δt²                       (exact for the constant
                  acceleration of the step)

So the reference is a piecewise-constant-acceleration trajectory: |ẍ_d| ≤ a_max always,
ẋ_d is continuous, and the controller gets ẍ_d from the limiter itself, never from
differentiating the (noisy, quantised) stick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from grc_hil.inputs.base import JoystickState

# deadman reasons (diagnostics / events)
NO_INPUT = "no_input"
STALE = "stale"
AXIS_ERROR = "error"
NOT_AVAILABLE = "not_available"
INVALID = "invalid"
ENABLE_RELEASED = "enable_released"
REARM = "waiting_for_neutral"
REASONS = (NO_INPUT, STALE, AXIS_ERROR, NOT_AVAILABLE, INVALID, ENABLE_RELEASED, REARM)


def dead_band(x: float, d: float) -> float:
    """Dead band with rescaling: 0 inside ±d, linear from 0 at the edge to ±1 at ±1."""
    a = abs(x)
    if a <= d:
        return 0.0
    return math.copysign(min(1.0, (a - d) / (1.0 - d)), x)


def expo(y: float, e: float) -> float:
    """Expo curve out = (1 − e)·y + e·y³; odd, monotonic for e ∈ [0, 1], fixes 0 and ±1."""
    return (1.0 - e) * y + e * y * y * y


def shape_axis(x: float, *, invert: bool = False, d: float = 0.0, e: float = 0.0) -> float:
    """Steps 1–3: normalised stick value → normalised velocity command in [-1, 1]."""
    if invert:
        x = -x
    x = max(-1.0, min(1.0, x))
    return expo(dead_band(x, d), e)


def rate_limit(v: float, target: float, dt: float, a_max: float) -> tuple[float, float]:
    """One step of the acceleration bound |dv/dt| ≤ a_max → (new v, acceleration used)."""
    a = max(-a_max, min(a_max, (target - v) / dt))
    v_new = v + a * dt
    if (target - v_new) * (target - v) <= 0.0:  # arrived (guards rounding overshoot)
        v_new = target
    return v_new, a


@dataclass(slots=True)
class ShaperParams:
    axis: int = 0
    invert: bool = False
    dead_band: float = 0.05
    expo: float = 0.0
    v_max: float = 1.0
    a_max: float = 1.0
    deadman_s: float = 0.2
    enable_button: int | None = None
    rearm_at_neutral: bool = True


class Shaper:
    """Steps 1–7 above: `step(state, t)` → (x_d, ẋ_d, ẍ_d). Stateful, deterministic."""

    def __init__(self, params: ShaperParams, x0: float = 0.0):
        self.p = params
        self.reset(x0)

    def reset(self, x0: float = 0.0, t: float | None = None) -> None:
        self.x = float(x0)
        self.v = 0.0
        self.a = 0.0
        self.t = t
        self.armed = not self.p.rearm_at_neutral
        self.reason: str | None = NO_INPUT
        self.raw: float | None = None
        self.target = 0.0
        self.trips = dict.fromkeys(REASONS, 0)

    def deadman(self, state: JoystickState | None, t: float) -> str | None:
        """Why the stick must not command motion now (None: it may)."""
        p = self.p
        if state is None:
            return NO_INPUT
        if not t - state.stamp <= p.deadman_s:  # also catches a NaN stamp
            return STALE
        status = state.status(p.axis)
        if status != "ok":
            return AXIS_ERROR if status == "error" else NOT_AVAILABLE
        if state.axis(p.axis) is None:
            return INVALID
        if p.enable_button is not None and not state.button(p.enable_button):
            return ENABLE_RELEASED
        return None

    def step(self, state: JoystickState | None, t: float) -> tuple[float, float, float]:
        p = self.p
        if self.t is None or not math.isfinite(t):
            if self.t is None and math.isfinite(t):
                self.t = t
            return self.sample()
        dt = t - self.t
        if not dt > 0.0:  # time did not advance: same sample, no integration
            return self.sample()
        self.t = t
        reason = self.deadman(state, t)
        self.raw = None if state is None else state.axis(p.axis)
        y = 0.0
        if reason is None and self.raw is not None:
            y = shape_axis(self.raw, invert=p.invert, d=p.dead_band, e=p.expo)
            if not self.armed:
                if y == 0.0:
                    self.armed = True
                else:
                    reason = REARM
        else:
            self.armed = not p.rearm_at_neutral
        if reason is not None:
            if reason != self.reason:
                self.trips[reason] += 1
            y = 0.0
        self.reason = reason
        self.target = max(-p.v_max, min(p.v_max, p.v_max * y))
        v0 = self.v
        self.v, self.a = rate_limit(v0, self.target, dt, p.a_max)
        self.x += v0 * dt + 0.5 * self.a * dt * dt
        return self.sample()

    def sample(self) -> tuple[float, float, float]:
        return (self.x, self.v, self.a)

    def diagnostics(self) -> dict:
        return {
            "x_d": self.x,
            "xd_dot": self.v,
            "xd_ddot": self.a,
            "target": self.target,
            "raw": self.raw,
            "armed": self.armed,
            "deadman": self.reason,
            "deadman_trips": {k: v for k, v in self.trips.items() if v},
        }
