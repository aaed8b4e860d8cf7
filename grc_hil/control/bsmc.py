"""Model-free backstepping sliding-mode control (BSMC) baseline.

"Model-free" here means: no plant parameters, only the chain structure of Table 1 and
nominal input gains ĝ_i given as tuning (guesses, in profile units). The chain runs from
the error state x_a (a = spec.error_state) down to the state x_m of the main real input:

    ẋ_i ≈ ĝ_i x_{i+1} + f_i   (i = a … m−1),     ẋ_m ≈ ĝ_m u + f_m,   f_i unknown.

Backstepping with command-filtered virtual controls (dynamic surface control):

    e_a = x_a − r,                α_a = (ṙ − c_a e_a) / ĝ_a
    e_i = x_i − ᾱ_{i−1},          α_i = (dᾱ_{i−1}/dt − c_i e_i − ĝ_{i−1} e_{i−1}) / ĝ_i
    τ_f dᾱ_i/dt + ᾱ_i = α_i       (first-order command filter; dᾱ/dt = (α − ᾱ)/τ_f,
                                   so no virtual control is differentiated numerically)
    s = e_m                       (sliding variable on the last error)
    u = (dᾱ_{m−1}/dt − ĝ_{m−1} e_{m−1} − c_m s − η·sat(s/Φ) − f̂_m) / ĝ_m

with the boundary-layer switching term η·sat(s/Φ). Optionally (`tde: true`) the lumped
uncertainty of the last link is estimated by time-delay estimation,
f̂_m(k) = LPF[(x_m(k) − x_m(k−1))/h − ĝ_m u(k−1)] with time constant `tde_tau`.
Every virtual and real control is clipped to its profile limits: α_a − ṙ (the correction
to the velocity, like GRC's u_0) to u_0's limits when a = 0, α_i to u_i's otherwise.
PMSM i_d: the shared aux PI (baseline.py).

Per-level keys (`c`, `g`) take one number (then `c_ratio` scales c level by level,
inner levels faster) or one number per level a … m.
"""

from __future__ import annotations

import math

from grc_hil.control.base import Controller
from grc_hil.control.baseline import AuxPI, Param, Structure, TuningError, check_tuning, clip, params_for

PARAMS = {
    "c": Param(
        5.0,
        "backstepping gains c_a … c_m, 1/s (one value, or one per level; the last "
        "is the sliding-surface gain)",
        kind="floats",
        positive=True,
    ),
    "c_ratio": Param(3.0, "when `c` is one value: c_i = c·c_ratio^(i−a), inner levels faster", positive=True),
    "g": Param(
        1.0,
        "nominal chain gains ĝ_a … ĝ_m (one value, or one per level), state unit "
        "of x_{i+1} → rate of x_i; the last one is the input gain",
        kind="floats",
    ),
    "eta": Param(1.0, "switching gain η, in units of the last state per second", min=0.0),
    "phi": Param(1.0, "boundary-layer width Φ, unit of the last state", positive=True),
    "tau_f": Param(0.01, "command-filter time constant τ_f, s", positive=True),
    "tde": Param(False, "estimate the last link's lumped uncertainty by time-delay estimation", kind="bool"),
    "tde_tau": Param(0.005, "low-pass time constant of the TDE estimate, s", positive=True),
}


class BSMC(Controller):
    name = "bsmc"

    def __init__(self, spec, tuning=None):
        super().__init__(spec, tuning)
        self.params = params_for(spec, PARAMS)
        p = self.p = check_tuning(self.name, self.params, tuning)
        st = self.st = Structure(spec)
        self.a, self.m = st.j, st.main
        L = self.levels = self.m - self.a + 1
        self.c = self._per_level("c", p["c"], L, ratio=p["c_ratio"])
        self.g = self._per_level("g", p["g"], L)
        if any(g == 0.0 for g in self.g):
            raise TuningError(self.name, "g", "nominal gains must not be 0")
        self.aux = AuxPI(st, p, self.dt) if st.aux else None
        self._filt = 1.0 - math.exp(-self.dt / p["tau_f"])
        self._tde = 1.0 - math.exp(-self.dt / p["tde_tau"])
        self.reset()

    def _per_level(self, key, values, L, ratio=None):
        if len(values) == 1:
            r = ratio if ratio is not None else 1.0
            return [values[0] * r**i for i in range(L)]
        if len(values) != L:
            raise TuningError(
                self.name,
                key,
                f"expected one value or {L} (one per level x{self.a + 1}…x{self.m + 1}), got {len(values)}",
            )
        return list(values)

    def reset(self):
        L = self.levels
        self.alpha_f: list[float | None] = [None] * (L - 1)  # filtered virtual controls ᾱ
        self.e = [0.0] * L
        self.s = 0.0
        self.u = 0.0
        self.f_hat = 0.0
        self._x_prev = None
        if self.aux:
            self.aux.reset()

    def update(self, x, ref):
        st, p, c, g, a = self.st, self.p, self.c, self.g, self.a
        lo, hi = st.lo, st.hi
        L = self.levels
        r, rdot = st.reference(ref)
        e = self.e
        e[0] = x[a] - r
        alpha = (rdot - c[0] * e[0]) / g[0]
        if a == 0:  # the velocity correction is bounded like GRC's u_0
            alpha = rdot + clip(alpha - rdot, lo[0], hi[0])
        else:
            alpha = clip(alpha, lo[a], hi[a])
        for i in range(1, L):
            af = self.alpha_f[i - 1]
            if af is None:
                af = alpha  # start the filter on its input: no initial transient
            dalpha = (alpha - af) / p["tau_f"]
            self.alpha_f[i - 1] = af + self._filt * (alpha - af)
            e[i] = x[a + i] - af
            if i < L - 1:
                alpha = (dalpha - c[i] * e[i] - g[i - 1] * e[i - 1]) / g[i]
                alpha = clip(alpha, lo[a + i], hi[a + i])
            else:
                s = self.s = e[i]
                xm = x[self.m]
                if p["tde"] and self._x_prev is not None:
                    raw = (xm - self._x_prev) / self.dt - g[i] * self.u
                    self.f_hat += self._tde * (raw - self.f_hat)
                self._x_prev = xm
                sw = p["eta"] * clip(s / p["phi"], -1.0, 1.0)
                u = (dalpha - g[i - 1] * e[i - 1] - c[i] * s - sw - self.f_hat) / g[i]
                self.u = clip(u, lo[self.m], hi[self.m])
        return st.assemble(self.u, self.aux.step(x) if self.aux else {})

    def diagnostics(self):
        return {"e": list(self.e), "s": self.s, "f_hat": self.f_hat, "u": self.u}


CONTROLLER = BSMC
