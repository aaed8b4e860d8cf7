"""State mapping: measured signals (SI) → the controller's state vector x, per the profile.

x_j = scale_j · (signal − offset_j), where the signal may be a difference of two signals
(P_l = p_a − p_b) or a Park transform of phase currents. This is the only place where
sensor values become states (the loop's, in `grc-hil run` and in `sim` alike).
"""

from __future__ import annotations

import math

_INV_SQRT3 = 1.0 / math.sqrt(3.0)


def park(i_a: float, i_b: float, theta_e: float) -> tuple[float, float]:
    """Amplitude-invariant Park transform with i_c = −i_a − i_b: (i_d, i_q), through Clarke's
    i_α = i_a, i_β = (i_a + 2 i_b)/√3 (the same as ⅔ Σ over the three phases, with two
    trigonometric calls instead of six).

    Inverse: i_a = i_d cos θ − i_q sin θ, i_b = i_d cos(θ − 2π/3) − i_q sin(θ − 2π/3)."""
    c, s = math.cos(theta_e), math.sin(theta_e)
    i_beta = (i_a + 2.0 * i_b) * _INV_SQRT3
    return i_a * c + i_beta * s, i_beta * c - i_a * s


class StateMap:
    """Compiled from a ControlSpec once; `states(values)` runs every cycle."""

    def __init__(self, spec):
        self._plan = []
        for s in spec.states:
            self._plan.append((s.signal.kind, s.signal.sources, s.scale, s.offset))
        self.signals = spec.signals_used
        # sample_states' plan: (step, a, b, c, scale, offset) with the sources spelled out;
        # step: _DIRECT, _DIFFERENCE, or a Park output (_PARK_D/_PARK_Q) that computes the
        # transform (_NEW) or takes the one the state before it computed on the same
        # sources, as `states` does
        steps = []
        last = None
        for kind, src, scale, offset in self._plan:
            if kind == "direct":
                steps.append((_DIRECT, src[0], "", "", scale, offset))
            elif kind == "difference":
                steps.append((_DIFFERENCE, src[0], src[1], "", scale, offset))
            else:
                new = last is None or last != src
                last = src
                step = (_PARK_D if kind == "park_d" else _PARK_Q) | (_NEW if new else 0)
                steps.append((step, src[0], src[1], src[2], scale, offset))
        self._steps = tuple(steps)

    def states(self, values: dict[str, float]) -> list[float]:
        """values: signal name → latest value (floats). Missing signals raise KeyError."""
        out = []
        dq = None  # i_d and i_q share one transform
        for kind, src, scale, offset in self._plan:
            if kind == "direct":
                raw = values[src[0]]
            elif kind == "difference":
                raw = values[src[0]] - values[src[1]]
            else:
                if dq is None or dq[0] != src:
                    dq = (src, park(values[src[0]], values[src[1]], values[src[2]]))
                raw = dq[1][0] if kind == "park_d" else dq[1][1]
            out.append(scale * (raw - offset))
        return out

    def sample_states(self, samples) -> list[float]:
        """`states` from samples (signal name → object with ``.value``), read in place: the
        loop's hot path, no intermediate dict. Missing signals raise KeyError."""
        out = []
        i_d = i_q = 0.0
        for step, a, b, c, scale, offset in self._steps:
            if step == _DIRECT:
                raw = samples[a].value
            elif step == _DIFFERENCE:
                raw = samples[a].value - samples[b].value
            else:
                if step & _NEW:
                    i_d, i_q = park(samples[a].value, samples[b].value, samples[c].value)
                raw = i_d if step & _PARK_D else i_q
            out.append(scale * (raw - offset))
        return out


_DIRECT, _DIFFERENCE, _PARK_D, _PARK_Q, _NEW = 0, 1, 2, 4, 8


class Neutral:
    """Controller adapter for a loop that limits physical commands: adds each real input's
    neutral to the controller's centred output (see ControlLaw.neutral)."""

    def __init__(self, controller, neutrals):
        self.controller = controller
        self.neutrals = tuple(neutrals)

    def update(self, x, ref):
        return [u + n for u, n in zip(self.controller.update(x, ref), self.neutrals)]

    def reset(self):
        self.controller.reset()

    def diagnostics(self):
        return self.controller.diagnostics()

    def snapshot(self):
        return self.controller.snapshot()

    def __getattr__(self, name):  # u_sat, chi_hat, ... of the wrapped controller
        return getattr(self.controller, name)
