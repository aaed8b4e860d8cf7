"""Reference trajectories x_d(t) with analytic derivatives (ẋ_d, ẍ_d).

The controller never differentiates a reference numerically: every generator returns
the position and its first two derivatives in closed form.

Kinds (a profile's `reference.kind`):
- `quintic`: one quintic segment with general boundary values (Jazar, ch. 13).
- `via_points`: a sequence of quintic segments through via points, with velocities and
  accelerations at each point (default: rest at the ends, continuous interior velocity
  from the neighbouring slopes).
- `trapezoid`: a trapezoidal velocity profile from q0 to q1 with v_max, a_max.
- `velocity`: a piecewise-linear velocity program [[t, v], ...] (a joystick-like
  script of steps, ramps and reversals), x_d is its exact integral.
All of them may repeat (`repeat: true`) or hold their last value after the end.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod

from grc_hil.errors import ConfigError

MAX_MAGNITUDE = 1e6  # positions, velocities, times of a reference (s, m, rad): a day is 86400 s
MIN_POSITIVE = 1e-3  # durations, v_max, a_max: smaller ones make the quintic's 1/T⁵ overflow


class Reference(ABC):
    duration: float = 0.0
    #: when the program's first segment starts (s): it holds its start state before
    t_start: float = 0.0
    #: where the program starts when its axis enters RUNNING (`Start`): "measured" (from the
    #: axis' measured state) or "program" (x_d(0) as written, wherever the axis is)
    start: str = "program"

    @abstractmethod
    def sample(self, t: float) -> tuple[float, float, float]:
        """(x_d, ẋ_d, ẍ_d) at time t (s)."""


START_MODES = ("measured", "program")
#: a quintic rest-to-rest over distance D and time T peaks at 15/8 D/T in velocity and at
#: 10/√3 D/T² in acceleration
_V_PEAK, _A_PEAK = 15.0 / 8.0, 10.0 / math.sqrt(3.0)


class Approach(Reference):
    """A program entered from where the axis is: a quintic from rest at the measured x to
    the program's (x_d, ẋ_d, ẍ_d)(0) over `T` s, then the program, `T` s late. From rest, not
    from the measured ẋ: an axis caught moving away (a load backdriving it) would otherwise
    get a reference that first runs on with it, for most of T."""

    def __init__(self, program: Reference, x0: float, T: float):
        self.program, self.T = program, T
        q1, v1, a1 = program.sample(0.0)
        self._c = quintic_coefficients(0.0, T, x0, 0.0, 0.0, q1, v1, a1)
        self.duration = T + program.duration

    def sample(self, t):
        if t < self.T:
            return _poly(self._c, t)
        return self.program.sample(t - self.T)


class Shifted(Reference):
    """A velocity-tracking program moved to the axis' measured position: x_d + offset."""

    def __init__(self, program: Reference, offset: float):
        self.program, self.offset = program, offset
        self.duration = program.duration

    def sample(self, t):
        x, v, a = self.program.sample(t)
        return x + self.offset, v, a


class Start:
    """How an axis enters its program on each entry to RUNNING (`Reference.start`).

    "measured": when the axis is further from x_d(0) than the program itself moves in two
    cycles (at its peak |ẋ_d| and |ẍ_d|, sampled once here), tracking x1, an `Approach`
    first, from rest and no faster than the program moves; tracking x2 (a velocity program, whose
    positions are relative), the program moved to the measured x1. Nearer, and with
    "program", the program as written."""

    def __init__(self, program: Reference, error_state: int = 0, samples: int = 4000):
        self.program, self.error_state = program, error_state
        self.x0 = program.sample(0.0)[0]
        # to its end: a program that starts late (t0) holds still until then
        span = program.t_start + (program.duration if program.duration > 0 else 1.0)
        v_max = a_max = 0.0
        for i in range(samples + 1):
            _, v, a = program.sample(span * i / samples)
            v_max, a_max = max(v_max, abs(v)), max(a_max, abs(a))
        self.v_max, self.a_max = v_max, a_max

    def enter(self, x: float, period: float) -> tuple[Reference, float]:
        """The reference for this entry and its approach time (0: none)."""
        prog = self.program
        d = abs(x - self.x0)
        if prog.start != "measured" or not math.isfinite(d):
            return prog, 0.0
        two = 2.0 * period
        if not d > self.v_max * two + 0.5 * self.a_max * two * two:
            return prog, 0.0  # nearer than the program moves in two cycles (or it never moves)
        T = 0.0
        if self.v_max > 0:
            T = _V_PEAK * d / self.v_max
        if self.a_max > 0:
            T = max(T, math.sqrt(_A_PEAK * d / self.a_max))
        if not T > 0:  # a program that never moves: nothing to pace an approach by
            return prog, 0.0
        if self.error_state == 1:
            return Shifted(prog, x - self.x0), 0.0
        return Approach(prog, x, T), T


def quintic_coefficients(t0, tf, q0, v0, a0, q1, v1, a1):
    """Coefficients c0..c5 of q(τ) = Σ c_i τ^i, τ = t − t0, meeting position, velocity
    and acceleration at both ends (the 6×6 boundary-value system of Jazar ch. 13,
    solved in closed form)."""
    T = tf - t0
    if not T > 0:
        raise ValueError("quintic segment needs tf > t0")
    h = q1 - q0
    c0, c1, c2 = q0, v0, 0.5 * a0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T * T) / (2 * T**3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T * T) / (2 * T**4)
    c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T * T) / (2 * T**5)
    return (c0, c1, c2, c3, c4, c5)


def _poly(c, tau):
    c0, c1, c2, c3, c4, c5 = c
    x = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
    v = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
    a = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
    return x, v, a


class Segments(Reference):
    """Piecewise quintic: a list of (t0, tf, coefficients)."""

    def __init__(self, segments, t_start=0.0, repeat=False):
        self.segments = segments
        self.t_start = t_start
        self.repeat = repeat
        self._starts = [s[0] for s in segments]
        self.duration = segments[-1][1] - segments[0][0]

    def sample(self, t):
        t = t - self.t_start
        first = self.segments[0]
        if t < first[0]:
            x, _, _ = _poly(first[2], 0.0)
            return x, 0.0, 0.0
        if self.repeat and self.duration > 0:
            t = first[0] + math.fmod(t - first[0], self.duration)
        i = bisect.bisect_right(self._starts, t) - 1
        t0, tf, c = self.segments[i]
        if t > tf:  # after the last segment: hold its end state
            x, v, a = _poly(c, tf - t0)
            if abs(v) > 0.0 or abs(a) > 0.0:  # keep moving at the end velocity
                return x + v * (t - tf), v, 0.0
            return x, 0.0, 0.0
        return _poly(c, t - t0)


class Trapezoid(Reference):
    """Trapezoidal velocity from q0 to q1 (triangular when v_max is not reached)."""

    def __init__(self, q0, q1, v_max, a_max, t_start=0.0):
        self.q0, self.t_start = q0, t_start
        h = q1 - q0
        self.sign = 1.0 if h >= 0 else -1.0
        h = abs(h)
        self.a = a_max
        ta = v_max / a_max
        if a_max * ta * ta >= h:  # triangular
            ta = math.sqrt(h / a_max)
            v_max = a_max * ta
        self.v = v_max
        self.ta = ta
        self.tc = (h - a_max * ta * ta) / v_max if v_max > 0 else 0.0
        self.h = h
        self.duration = 2 * ta + self.tc

    def sample(self, t):
        t = t - self.t_start
        s, a, v, ta, tc = self.sign, self.a, self.v, self.ta, self.tc
        if t <= 0:
            return self.q0, 0.0, 0.0
        if t < ta:
            return self.q0 + s * 0.5 * a * t * t, s * a * t, s * a
        if t < ta + tc:
            return self.q0 + s * (0.5 * a * ta * ta + v * (t - ta)), s * v, 0.0
        if t < 2 * ta + tc:
            td = 2 * ta + tc - t
            return self.q0 + s * (self.h - 0.5 * a * td * td), s * a * td, -s * a
        return self.q0 + s * self.h, 0.0, 0.0


class VelocityProgram(Reference):
    """ẋ_d piecewise linear through [[t, v], ...]; x_d its exact integral, ẍ_d the slope."""

    def __init__(self, points, x0=0.0, t_start=0.0, repeat=False):
        self.t = [p[0] for p in points]
        self.v = [p[1] for p in points]
        self.x0, self.t_start, self.repeat = x0, t_start, repeat
        self.duration = self.t[-1] - self.t[0]
        # position at each knot (trapezoid rule is exact for piecewise-linear v)
        self.xk = [x0]
        for i in range(1, len(self.t)):
            dt = self.t[i] - self.t[i - 1]
            self.xk.append(self.xk[-1] + 0.5 * (self.v[i] + self.v[i - 1]) * dt)

    def sample(self, t):
        t = t - self.t_start
        tt, vv, xk = self.t, self.v, self.xk
        laps = 0.0
        if self.repeat and self.duration > 0 and t > tt[-1]:
            n = math.floor((t - tt[0]) / self.duration)
            t -= n * self.duration
            laps = n * (xk[-1] - xk[0])
        if t <= tt[0]:
            return self.x0 + vv[0] * (t - tt[0]), vv[0], 0.0
        if t >= tt[-1]:
            return laps + xk[-1] + vv[-1] * (t - tt[-1]), vv[-1], 0.0
        i = bisect.bisect_right(tt, t) - 1
        dt = tt[i + 1] - tt[i]
        slope = (vv[i + 1] - vv[i]) / dt if dt > 0 else 0.0
        tau = t - tt[i]
        v = vv[i] + slope * tau
        return laps + xk[i] + vv[i] * tau + 0.5 * slope * tau * tau, v, slope


# --- building from a profile's `reference:` section ------------------------------------


def _num(d, key, where, source, default=None, positive=False):
    if key not in d:
        if default is None:
            raise ConfigError(source, f"{where}.{key}", "missing required key")
        return float(default)
    v = d[key]
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or abs(v) > MAX_MAGNITUDE
        or not math.isfinite(v)
    ):
        raise ConfigError(
            source, f"{where}.{key}", f"expected a finite number within ±{MAX_MAGNITUDE:g}, got {v!r}"
        )
    if positive and not v >= MIN_POSITIVE:
        raise ConfigError(source, f"{where}.{key}", f"must be ≥ {MIN_POSITIVE:g}, got {v!r}")
    return float(v)


_KEYS = {
    "quintic": {"q0", "q1", "v0", "v1", "a0", "a1", "t0", "duration", "hold"},
    "via_points": {"points", "repeat"},
    "trapezoid": {"q0", "q1", "v_max", "a_max", "t0"},
    "velocity": {"points", "x0", "repeat"},
}
_COMMON = {"kind", "error_state", "limits", "remote", "joystick", "start"}


def build_reference(section: dict, source: str, where: str = "reference") -> Reference:
    """Build the generator a profile's `reference:` section names (kind + its keys), and
    how its axis enters it (`start`: "measured", the default, or "program"; see `Start`)."""
    if not isinstance(section, dict):
        raise ConfigError(source, where, "expected a mapping")
    start = section.get("start", "measured")
    if start not in START_MODES:
        raise ConfigError(source, f"{where}.start", f"expected one of {list(START_MODES)}, got {start!r}")
    ref = _build(section, source, where)
    ref.start = start
    return ref


def _build(section: dict, source: str, where: str) -> Reference:
    kind = section.get("kind")
    if kind not in _KEYS:
        raise ConfigError(
            source, f"{where}.kind", f"unknown reference kind {kind!r}; expected one of {sorted(_KEYS)}"
        )
    unknown = set(section) - _KEYS[kind] - _COMMON
    if unknown:
        raise ConfigError(source, f"{where}.{sorted(unknown)[0]}", f"unknown key for reference kind {kind!r}")
    s = section
    if kind == "quintic":
        t0 = _num(s, "t0", where, source, 0.0)
        T = _num(s, "duration", where, source, positive=True)
        c = quintic_coefficients(
            0.0,
            T,
            _num(s, "q0", where, source),
            _num(s, "v0", where, source, 0),
            _num(s, "a0", where, source, 0),
            _num(s, "q1", where, source),
            _num(s, "v1", where, source, 0),
            _num(s, "a1", where, source, 0),
        )
        return Segments([(0.0, T, c)], t_start=t0)
    if kind == "via_points":
        pts = s.get("points")
        if not isinstance(pts, list) or len(pts) < 2:
            raise ConfigError(source, f"{where}.points", "expected a list of at least two points")
        parsed = []
        for i, p in enumerate(pts):
            pw = f"{where}.points[{i}]"
            if not isinstance(p, dict):
                raise ConfigError(source, pw, "expected a mapping with t, q (and optional v, a)")
            extra = set(p) - {"t", "q", "v", "a"}
            if extra:
                raise ConfigError(source, f"{pw}.{sorted(extra)[0]}", "unknown key")
            parsed.append([_num(p, "t", pw, source), _num(p, "q", pw, source), p.get("v"), p.get("a")])
        for i in range(1, len(parsed)):
            if not parsed[i][0] >= parsed[i - 1][0] + MIN_POSITIVE:
                raise ConfigError(
                    source, f"{where}.points[{i}].t", f"times must increase (by ≥ {MIN_POSITIVE:g} s)"
                )
        n = len(parsed)
        for i, p in enumerate(parsed):
            pw = f"{where}.points[{i}]"
            if p[2] is None:
                if i in (0, n - 1):
                    p[2] = 0.0
                else:  # mean of the neighbouring slopes, zero at a reversal
                    s0 = (p[1] - parsed[i - 1][1]) / (p[0] - parsed[i - 1][0])
                    s1 = (parsed[i + 1][1] - p[1]) / (parsed[i + 1][0] - p[0])
                    p[2] = 0.0 if s0 * s1 <= 0 else 0.5 * (s0 + s1)
            else:
                p[2] = _num({"v": p[2]}, "v", pw, source)
            p[3] = 0.0 if p[3] is None else _num({"a": p[3]}, "a", pw, source)
        segs = []
        for a, b in zip(parsed, parsed[1:]):
            segs.append((a[0], b[0], quintic_coefficients(a[0], b[0], a[1], a[2], a[3], b[1], b[2], b[3])))
        return Segments(segs, repeat=bool(s.get("repeat", False)))
    if kind == "trapezoid":
        return Trapezoid(
            _num(s, "q0", where, source),
            _num(s, "q1", where, source),
            _num(s, "v_max", where, source, positive=True),
            _num(s, "a_max", where, source, positive=True),
            _num(s, "t0", where, source, 0.0),
        )
    # velocity
    pts = s.get("points")
    if not isinstance(pts, list) or len(pts) < 2:
        raise ConfigError(source, f"{where}.points", "expected a list of at least two [t, v] pairs")
    parsed = []
    for i, p in enumerate(pts):
        if (
            not isinstance(p, (list, tuple))
            or len(p) != 2
            or not all(
                isinstance(q, (int, float))
                and not isinstance(q, bool)
                and abs(q) <= MAX_MAGNITUDE
                and math.isfinite(q)
                for q in p
            )
        ):
            raise ConfigError(source, f"{where}.points[{i}]", f"expected [t, v] numbers, got {p!r}")
        if parsed and not p[0] >= parsed[-1][0]:
            raise ConfigError(source, f"{where}.points[{i}]", "times must not decrease")
        parsed.append([float(p[0]), float(p[1])])
    return VelocityProgram(parsed, x0=_num(s, "x0", where, source, 0.0), repeat=bool(s.get("repeat", False)))
