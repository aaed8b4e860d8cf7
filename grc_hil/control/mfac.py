"""CFDL-MFAC baseline: compact-form dynamic-linearisation model-free adaptive control
(Hou & Jin, Model Free Adaptive Control, 2013, ch. 4).

The plant is seen as y(k+1) − y(k) = φ(k)·(u(k) − u(k−1)) with an unknown
pseudo-partial derivative φ(k). Each step, with Δu(k−1) = u(k−1) − u(k−2):

    φ̂(k) = φ̂(k−1) + η Δu(k−1) [Δy(k) − φ̂(k−1) Δu(k−1)] / (μ + Δu(k−1)²)   (estimator)
    φ̂(k) = φ̂(1)  if |φ̂(k)| ≤ ε_r, |Δu(k−1)| ≤ ε_r or sign φ̂(k) ≠ sign φ̂(1)  (reset)
    u(k) = u(k−1) + ρ φ̂(k) [y*(k+1) − y(k)] / (λ + φ̂(k)²)                    (control)

y is the error state (x1 or x2), y* its reference; y*(k+1) = r + h·ṙ from the analytic
reference derivative (what GRC is given too). u(k) is clipped to the main input's limits
and the clipped value is what is remembered, so the incremental law cannot wind up.
`decimation` runs the law every N loop periods (holding u in between), with h = N/rate.
PMSM i_d: the shared aux PI (baseline.py).
"""

from __future__ import annotations

import math

from grc_hil.control.base import Controller
from grc_hil.control.baseline import AuxPI, Param, Structure, check_tuning, clip, params_for

PARAMS = {
    "eta": Param(0.5, "estimator step size η ∈ (0, 2]", positive=True, max=2.0),
    "mu": Param(1.0, "estimator weight μ > 0 on the change of φ̂, command unit²", positive=True),
    "rho": Param(0.5, "control step size ρ ∈ (0, 1]", positive=True, max=1.0),
    "lam": Param(
        1.0,
        "control weight λ > 0 on the command increment, (error-state unit per command unit)²",
        positive=True,
    ),
    "phi0": Param(
        1.0,
        "initial and reset value φ̂(1), error-state unit per command unit "
        "per step; its sign is the control direction",
        allow_inf=False,
    ),
    "eps_r": Param(1e-5, "reset threshold ε_r on |φ̂| and |Δu|", min=0.0),
    "decimation": Param(1, "run the law every N loop periods", kind="int", min=1, max=1000),
}


class MFAC(Controller):
    name = "mfac"

    def __init__(self, spec, tuning=None):
        super().__init__(spec, tuning)
        self.params = params_for(spec, PARAMS)
        p = self.p = check_tuning(self.name, self.params, tuning)
        if p["phi0"] == 0.0:
            from grc_hil.control.baseline import TuningError

            raise TuningError(self.name, "phi0", "must not be 0 (its sign is the direction)")
        self.st = Structure(spec)
        self.lo, self.hi = self.st.lo[self.st.main], self.st.hi[self.st.main]
        self.h = self.dt * p["decimation"]
        self.aux = AuxPI(self.st, p, self.dt) if self.st.aux else None
        self.reset()

    def reset(self):
        p = self.p
        self.phi_hat = p["phi0"]
        self.u = clip(0.0, self.lo, self.hi)
        self.du = 0.0  # Δu(k−1)
        self.y_prev = None
        self.resets = 0
        self._tick = 0
        if self.aux:
            self.aux.reset()

    def _law(self, y, r, rdot):
        p = self.p
        phi0 = p["phi0"]
        if self.y_prev is not None:
            du = self.du
            dy = y - self.y_prev
            phi = self.phi_hat + p["eta"] * du * (dy - self.phi_hat * du) / (p["mu"] + du * du)
            eps = p["eps_r"]
            if abs(phi) <= eps or abs(du) <= eps or math.copysign(1.0, phi) != math.copysign(1.0, phi0):
                phi = phi0
                self.resets += 1
            self.phi_hat = phi
        phi = self.phi_hat
        y_star = r + self.h * rdot
        u = clip(self.u + p["rho"] * phi * (y_star - y) / (p["lam"] + phi * phi), self.lo, self.hi)
        self.du = u - self.u
        self.u = u
        self.y_prev = y

    def update(self, x, ref):
        st = self.st
        if self._tick == 0:
            r, rdot = st.reference(ref)
            self._law(x[st.j], r, rdot)
        self._tick = (self._tick + 1) % self.p["decimation"]
        return st.assemble(self.u, self.aux.step(x) if self.aux else {})

    def diagnostics(self):
        return {"phi_hat": self.phi_hat, "u": self.u, "resets": self.resets}


CONTROLLER = MFAC
