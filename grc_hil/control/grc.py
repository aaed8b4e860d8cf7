"""Model-free Generic Robust Control (GRC), eqs. 20–22 of the paper.

Subsystem j = 1..n (n = 3 or 4) has state x_j; control v = 0..n-1 drives subsystem v+1:

    z_1 = x_1 − x_d                     z_2 = x_2 − ẋ_d − Sat_0(u_0)          (eq. 20)
    z_j = x_j − x_jd  for j ≥ 3, with x_jd = Sat_{j−2}(u_{j−2}) (a chained state)
                                   or a constant (the PMSM's i_d, x_4d = 0)
    u_1 = −½(k_1 + ε_1 χ̂_1) z_2 − z_1,   u_v = −½(k_v + ε_v χ̂_v) z_{v+1} otherwise (eq. 21)
    dχ̂_v/dt = −γ_v δ_v χ̂_v + ½ ε_v γ_v z_{v+1}²                          (eq. 22)

A state j ≥ 3 may carry an outer integral layer (`integral: C` on x_j, its law under the
profile's controls as `ui<j>`; grc_hil.control.spec.IntegralLayer). It is the paper's
subsystem 1-2 pair (eqs. 20–22) reused with the integral of x_j's error as the outer state:

    z_I = C·∫(x_j − x_jd) dt                  (as z_1, with the time scale C)
    u_I = −½(k_I + ε_I χ̂_I) z_I               (as u_0, eq. 21)
    z_j = x_j − x_jd − Sat_I(u_I)             (as z_2 = x_2 − ẋ_d − Sat(u_0), eq. 20)
    u_{j−1} = −½(k + ε χ̂) z_j − z_I           (as u_1's first row of eq. 21)
    dχ̂_I/dt = −γ_I δ_I χ̂_I + ½ ε_I γ_I z_I²   (eq. 22)

A proportional layer holding x_j against a coupling d lets x_j − x_jd = d/g through (g its
gain); with the pair, x_j − x_jd → 0 for a constant d, Sat_I(u_I) settling at what the
proportional layer would let through and −z_I supplying the command. This is how the
PMSM's i_d is held at 0 against n_p ω L_q i_q (README "Readings of the paper"). The
integral is advanced after use (like χ̂), by forward Euler, and not at all while Sat clips
u_{j−1} in the direction the integration would push it (anti-windup: a saturated command
cannot wind z_I up). `reset` clears it.

Every u_v, virtual or real, is confined to [u_min, u_max] by Sat (eq. 19). The literal
form (`literal: true` in the profile, or the tuning {"literal": true}) leaves u_0
unsaturated, as eq. 19's s_10 = 1, s_20 = 0 say, and gives the PDA rows x_3d = ẍ_d as
Table 1 writes (the default chains x_3d = Sat(u_1) like every other row), and runs no
integral layer (the proportional layers of eq. 21 as printed). The adaptive
law is integrated exactly over each sample period with z held (zero-order hold), so it
is stable for any rate. The controller is built from a ControlSpec only: it sees
measurements, references, limits and gains, never plant parameters.

Plain floats, not numpy: for four scalars per step the interpreter is faster than
array dispatch (see `grc-hil bench`).
"""

from __future__ import annotations

import math
from operator import itemgetter

from grc_hil.control.base import Controller


def chi_hat_step(chi_hat: float, z: float, eps: float, gamma: float, delta: float, dt: float) -> float:
    """Exact solution of eq. 22 over dt for z held constant.

    dχ̂/dt = −a χ̂ + b with a = γδ, b = ½εγz²  ⇒  χ̂(t+dt) = χ̂ e^{−a dt} + (b/a)(1 − e^{−a dt}).
    """
    a = gamma * delta
    b = 0.5 * eps * gamma * z * z
    if a == 0.0:
        return chi_hat + b * dt
    decay = math.exp(-a * dt)
    return chi_hat * decay + (b / a) * (1.0 - decay)


class GRC(Controller):
    name = "grc"

    def __init__(self, spec, tuning=None):
        super().__init__(spec, tuning)
        tuning = dict(tuning or {})
        unknown = set(tuning) - {"literal"}
        if unknown:
            raise ValueError(
                f"GRC takes no tuning {sorted(unknown)} (its gains are in the profile's controls)"
            )
        lit = tuning.get("literal", spec.literal)
        if not isinstance(lit, bool):
            raise ValueError(f"GRC tuning literal must be true or false, got {lit!r}")
        self.literal = lit
        #: literal PDA: x_3d = ẍ_d (Table 1) instead of Sat(u_1)
        self._acc_ref = lit and spec.kind in ("pda", "pda_valve")
        # ẍ_d comes in x1 units/s²; x3 is the acceleration in its own units
        self._acc_factor = spec.states[2].scale / spec.states[0].scale if spec.n >= 3 else 1.0
        n = spec.n
        laws = spec.controls
        self._n = n
        self._half_k = [0.5 * c.k for c in laws]
        self._half_eps = [0.5 * c.eps for c in laws]
        self._lo = [c.u_min for c in laws]
        self._hi = [c.u_max for c in laws]
        # exact-discretisation coefficients of eq. 22 (see chi_hat_step)
        self._decay = []
        self._gain = []
        for c in laws:
            a = c.gamma * c.delta
            if a > 0.0:
                d = math.exp(-a * self.dt)
                self._decay.append(d)
                self._gain.append(0.5 * c.eps * c.gamma * (1.0 - d) / a)
            else:
                self._decay.append(1.0)
                self._gain.append(0.5 * c.eps * c.gamma * self.dt)
        # x_jd for j ≥ 3: index of the control whose Sat is the desired value, or a constant
        self._desired = [s.desired for s in spec.states]
        self._real = spec.real_inputs
        # integral layers (none in the literal form): per state j, its constants or None
        #: (C·dt, ½k_I, ½ε_I, u_min, u_max, eq. 22's decay, gain) of x_j's integral layer
        self._int: list[tuple[float, float, float, float, float, float, float] | None] = [None] * n
        self._int_names: list[tuple[int, str]] = []
        for j, s in enumerate(spec.states):
            layer = s.integral
            if layer is None or lit:
                continue
            c = layer.law
            a = c.gamma * c.delta
            d = math.exp(-a * self.dt) if a > 0.0 else 1.0
            g = 0.5 * c.eps * c.gamma * ((1.0 - d) / a if a > 0.0 else self.dt)
            self._int[j] = (layer.scale * self.dt, 0.5 * c.k, 0.5 * c.eps, c.u_min, c.u_max, d, g)
            self._int_names.append((j, layer.key))
        #: (name, u_min, u_max) of each integral layer, in the order of snapshot()'s fifth item
        self.integral_layers = tuple((key, self._int[j][3], self._int[j][4]) for j, key in self._int_names)  # type: ignore[index]
        idx = [j for j, _ in self._int_names]
        #: the integral layers' entries of a per-state list as a tuple (one itemgetter call)
        self._pick_int = itemgetter(*idx) if len(idx) > 1 else (lambda v, j=idx[0]: (v[j],)) if idx else None
        #: the real inputs' u_sat values (two or more: one itemgetter call)
        self._pick = itemgetter(*self._real) if len(self._real) > 1 else None
        # per subsystem: (½k, ½ε, u_min, u_max, decay, gain); for j ≥ 3 after (j, d, x_jd)
        # with d the control whose Sat is x_jd, _CONSTANT (x_jd as given) or _ACC_REF
        # (x_jd = ẍ_d in x3 units), and before its integral layer's constants (or None), so
        # `update` unpacks one tuple per subsystem
        self._laws = tuple(zip(self._half_k, self._half_eps, self._lo, self._hi, self._decay, self._gain))
        rows = []
        for j, d in enumerate(self._desired):
            if j < 2:
                continue
            if j == 2 and self._acc_ref:
                kind, xjd = _ACC_REF, 0.0
            elif type(d) is int:
                kind, xjd = d, 0.0
            else:
                kind, xjd = _CONSTANT, d
            rows.append((j, kind, xjd, *self._laws[j], self._int[j]))
        self._rows = tuple(rows)
        self.chi_hat = [c.chi_hat0 for c in laws]
        self.z = [0.0] * n
        self.u = [0.0] * n
        self.u_sat = [0.0] * n
        self._reset_integrals()

    def _reset_integrals(self):
        n = self._n
        #: per state j with an integral layer: z_I, χ̂_I, u_I and Sat_I(u_I) (0 elsewhere)
        self.z_I = [0.0] * n
        self.chi_I = [
            s.integral.law.chi_hat0 if s.integral is not None and self._int[j] is not None else 0.0
            for j, s in enumerate(self.spec.states)
        ]
        self.u_I = [0.0] * n
        self.u_I_sat = [0.0] * n
        self._int_lists = (self.z_I, self.chi_I, self.u_I, self.u_I_sat)

    def reset(self):
        self.chi_hat = [c.chi_hat0 for c in self.spec.controls]
        self.z = [0.0] * self._n
        self.u = [0.0] * self._n
        self.u_sat = [0.0] * self._n
        self._reset_integrals()

    def update(self, x, ref):
        chi, z, u, us = self.chi_hat, self.z, self.u, self.u_sat
        # Sat (eq. 19) inline: hi above, lo below, u itself otherwise (NaN passes through).
        # Each χ̂_v shapes only u_v, so eq. 22 advances it right after that use: the new
        # χ̂_v shapes the next step's command, as in the equations' order.
        # subsystem 1 → virtual u_0
        laws = self._laws
        hk, he, lo, hi, decay, gain = laws[0]
        z1 = x[0] - ref[0]
        z[0] = z1
        c = chi[0]
        u0 = -(hk + he * c) * z1
        chi[0] = c * decay + gain * z1 * z1
        u[0] = u0
        if self.literal:
            u0s = u0
        else:
            u0s = hi if u0 > hi else lo if u0 < lo else u0
        us[0] = u0s
        # subsystem 2 → u_1
        hk, he, lo, hi, decay, gain = laws[1]
        z2 = x[1] - ref[1] - u0s
        z[1] = z2
        c = chi[1]
        u1 = -(hk + he * c) * z2 - z1
        chi[1] = c * decay + gain * z2 * z2
        u[1] = u1
        us[1] = hi if u1 > hi else lo if u1 < lo else u1
        # subsystems 3, 4
        for j, d, xjd, hk, he, lo, hi, decay, gain, layer in self._rows:
            if d >= 0:
                xjd = us[d]
            elif d == _ACC_REF:
                xjd = ref[2] * self._acc_factor
            if layer is not None:
                # the 1-2 pair form (module docstring): z_I outside, x_j inside
                c_dt, hki, hei, loi, hii, deci, gaini = layer
                z_i, chi_i, u_i, u_is = self._int_lists
                e = x[j] - xjd
                zi = z_i[j]
                ci = chi_i[j]
                ui = -(hki + hei * ci) * zi
                chi_i[j] = ci * deci + gaini * zi * zi
                u_i[j] = ui
                uis = hii if ui > hii else loi if ui < loi else ui
                u_is[j] = uis
                zj = e - uis
                z[j] = zj
                c = chi[j]
                uj = -(hk + he * c) * zj - zi
                chi[j] = c * decay + gain * zj * zj
                u[j] = uj
                ujs = hi if uj > hi else lo if uj < lo else uj
                us[j] = ujs
                # advance after use; not while Sat clips u in the direction −z_I would push
                # it (z_I grows with e, and u falls with z_I)
                if not ((uj > ujs and e < 0.0) or (uj < ujs and e > 0.0)):
                    z_i[j] = zi + c_dt * e
                continue
            zj = x[j] - xjd
            z[j] = zj
            c = chi[j]
            uj = -(hk + he * c) * zj
            chi[j] = c * decay + gain * zj * zj
            u[j] = uj
            us[j] = hi if uj > hi else lo if uj < lo else uj
        pick = self._pick
        return list(pick(us)) if pick is not None else [us[v] for v in self._real]

    def snapshot(self):
        pi = self._pick_int
        if pi is None:
            return (tuple(self.z), tuple(self.chi_hat), tuple(self.u), tuple(self.u_sat))
        return (
            tuple(self.z),
            tuple(self.chi_hat),
            tuple(self.u),
            tuple(self.u_sat),
            (pi(self.z_I), pi(self.chi_I), pi(self.u_I), pi(self.u_I_sat)),
        )

    def diagnostics(self):
        d: dict = {
            "z": list(self.z),
            "chi_hat": list(self.chi_hat),
            "u": list(self.u),
            "u_sat": list(self.u_sat),
        }
        if self._int_names:
            #: the integral layers by their profile name (`ui4`): z_I, χ̂_I, u_I, Sat_I(u_I)
            d["integral"] = {
                key: {
                    "z": self.z_I[j],
                    "chi_hat": self.chi_I[j],
                    "u": self.u_I[j],
                    "u_sat": self.u_I_sat[j],
                    "u_min": self._int[j][3],  # type: ignore[index]
                    "u_max": self._int[j][4],  # type: ignore[index]
                }
                for j, key in self._int_names
            }
        return d


#: x_jd kinds of `GRC._rows` besides a control's index
_CONSTANT, _ACC_REF = -1, -2

CONTROLLER = GRC
