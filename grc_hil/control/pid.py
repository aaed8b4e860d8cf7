"""PID baseline: the classic industrial single loop (Åström & Hägglund discrete form).

Structure: one PID from the error state straight to the main real input:
    position profiles: x1 (x_L or θ) → u_q / V / valve;   velocity profiles: x2 → the same.
It ignores the inner states (currents, pressures, spool) on purpose: that is the
industrial practice the paper compares GRC against. On a PMSM the d-axis current is held
at 0 by a separate PI on x4 → u_d (`aux_k`, `aux_ti`; see baseline.py).

The law is `PIDCore` (baseline.py): set-point weights b (P) and c (D), derivative on the
measurement filtered with N, back-calculation anti-windup with T_t = √(T_i T_d) (T_i when
T_d = 0), output clipped to [u_min, u_max] of the main input.

Gains act in profile units: `k` is (command unit) per (error-state unit), e.g. V per mm.
"""

from __future__ import annotations

from grc_hil.control.base import Controller
from grc_hil.control.baseline import AuxPI, Param, PIDCore, Structure, check_tuning, params_for

PARAMS = {
    "k": Param(1.0, "proportional gain K, command unit per error-state unit", positive=True),
    "ti": Param(
        1.0,
        "integral time T_i, s (null or .inf: no integral action)",
        positive=True,
        nullable=True,
        allow_inf=True,
    ),
    "td": Param(0.0, "derivative time T_d, s (0: no derivative action)", min=0.0),
    "n": Param(10.0, "derivative filter: the D part is limited to gain K·N (8–20 typical)", positive=True),
    "b": Param(1.0, "set-point weight of the P part", min=0.0, max=1.0),
    "c": Param(
        0.0, "set-point weight of the D part (0: derivative on the measurement only)", min=0.0, max=1.0
    ),
    "tt": Param(
        None,
        "tracking time T_t of the back-calculation, s (null: √(T_i T_d), or T_i when T_d = 0)",
        positive=True,
        nullable=True,
    ),
    "anti_windup": Param(True, "back-calculation on (false only to show windup)", kind="bool"),
    "direction": Param(
        1, "+1 if a larger command raises the error state, −1 otherwise", kind="int", min=-1, max=1
    ),
}


class PID(Controller):
    name = "pid"

    def __init__(self, spec, tuning=None):
        super().__init__(spec, tuning)
        self.params = params_for(spec, PARAMS)
        p = self.p = check_tuning(self.name, self.params, tuning)
        if p["direction"] == 0:
            from grc_hil.control.baseline import TuningError

            raise TuningError(self.name, "direction", "must be +1 or −1")
        st = self.st = Structure(spec)
        self.sign = float(p["direction"])
        # PIDCore works on sign·y so that its positive K always corrects the error
        lo, hi = st.lo[st.main], st.hi[st.main]
        self.core = PIDCore(
            p["k"], p["ti"], p["td"], p["n"], p["b"], p["c"], p["tt"], self.dt, lo, hi, p["anti_windup"]
        )
        if self.sign < 0:  # u = −PID(−r, −y): flip the output limits with the signs
            self.core.lo, self.core.hi = -hi, -lo
        self.aux = AuxPI(st, p, self.dt) if st.aux else None
        self.u = 0.0

    def reset(self):
        self.core.reset()
        if self.aux:
            self.aux.reset()
        self.u = 0.0

    def update(self, x, ref):
        st, s = self.st, self.sign
        r, _ = st.reference(ref)
        self.u = u = s * self.core.step(s * r, s * x[st.j])
        return st.assemble(u, self.aux.step(x) if self.aux else {})

    def diagnostics(self):
        c = self.core
        return {
            "integral": c.I * self.sign,
            "derivative": c.D * self.sign,
            "u_unclipped": c.v * self.sign,
            "u": self.u,
        }


CONTROLLER = PID
