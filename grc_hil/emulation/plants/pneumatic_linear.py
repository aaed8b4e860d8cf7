"""Linearised pneumatic servo, third order (eq. 17).

    x''' = a1 x + a2 x' + a3 x'' + b u + b Δu + d − f_L(t)

a1, a2, a3 (usually negative: a2 ≈ −ω_n², a3 ≈ −2ζω_n for a pneumatic spring-mass), the
input gain b and the valve's neutral offset Δu (−5 V for a 0..10 V valve centred at 5 V)
are parameters; d is a constant disturbance and `load` adds time-varying ones (in m/s³,
against positive motion). Outputs position, velocity, acceleration.

Integrator: exact zero-order-hold discretisation (Φ = e^{A h}, Γ = ∫₀ʰ e^{A s} ds·B from
the matrix exponential of the augmented matrix, scaling and squaring), computed once
per sub-step length; a sub-step is then a 3×3 affine map in plain floats. It is exact
for constant inputs at any step and as stable as the model itself.
"""

from __future__ import annotations

import math

import numpy as np

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant

P = ParamSpec


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a 18-term Taylor series."""
    nrm = float(np.abs(M).sum(axis=1).max())
    j = max(0, int(math.ceil(math.log2(nrm))) + 1) if nrm > 0.5 else 0
    A = M / (2.0**j)
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 19):
        term = term @ A / k
        E = E + term
    for _ in range(j):
        E = E @ E
    return E


class PneumaticLinear(PhysicalPlant):
    model = "pneumatic_linear"
    SUMMARY = "linearised third-order pneumatic servo (eq. 17)"
    LOAD_UNIT = "m/s³ against positive motion"
    inputs = ("valve",)
    outputs = ("position", "velocity", "acceleration")
    DEFAULT_STEP = 1e-3
    PARAMS = (
        P("a1", "1/s³", "position coefficient a1", 0.0, "any"),
        P("a2", "1/s²", "velocity coefficient a2", check="any"),
        P("a3", "1/s", "acceleration coefficient a3", check="any"),
        P("b", "m/(s³·V)", "input gain b", check="any"),
        P("delta_u", "V", "valve neutral offset Δu", 0.0, "any"),
        P("d", "m/s³", "constant disturbance d", 0.0, "any"),
        P("u_min", "V", "lowest accepted command", 0.0, "any"),
        P("u_max", "V", "highest accepted command", 10.0, "any"),
    )
    INITIAL = (
        P("position", "m", "position", 0.0, "any"),
        P("velocity", "m/s", "velocity", 0.0, "any"),
        P("acceleration", "m/s²", "acceleration", 0.0, "any"),
    )

    def _setup(self):
        from grc_hil.errors import ConfigError

        p = self.p
        if p["b"] == 0:
            raise ConfigError(self.source, "plant.params.b", "must be non-zero (no input gain)")
        if p["u_max"] <= p["u_min"]:
            raise ConfigError(self.source, "plant.params.u_max", "must be above u_min")
        self.u = min(max(-p["delta_u"], p["u_min"]), p["u_max"])
        self._cache: dict[float, tuple] = {}

    def _set_initial(self, init):
        self.x, self.v, self.a = init["position"], init["velocity"], init["acceleration"]

    def _set_inputs(self, c):
        p = self.p
        u = c.get("valve", self.u)
        self.u = p["u_max"] if u > p["u_max"] else (p["u_min"] if u < p["u_min"] else u)

    def _discrete(self, h: float) -> tuple:
        d = self._cache.get(h)
        if d is None:
            p = self.p
            M = np.zeros((4, 4))
            M[0, 1] = M[1, 2] = 1.0
            M[2, :3] = (p["a1"], p["a2"], p["a3"])
            M[2, 3] = 1.0  # the affine input w = b(u+Δu) + d − f_L
            E = expm(M * h)
            d = tuple(float(v) for v in E[:3, :].ravel())
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[h] = d
        return d

    def _advance(self, n, h, sf):
        p = self.p
        f00, f01, f02, g0, f10, f11, f12, g1, f20, f21, f22, g2 = self._discrete(h)
        w0 = p["b"] * sf * (self.u + p["delta_u"]) + p["d"]  # gain ∝ supply pressure
        x, v, a = self.x, self.v, self.a
        w1 = w0 - self.load_now
        for _ in range(n):
            w = w1
            x, v, a = (
                f00 * x + f01 * v + f02 * a + g0 * w,
                f10 * x + f11 * v + f12 * a + g1 * w,
                f20 * x + f21 * v + f22 * a + g2 * w,
            )
        self.x, self.v, self.a = x, v, a

    def _values(self):
        return {"position": self.x, "velocity": self.v, "acceleration": self.a}
