"""Permanent-magnet synchronous motor in the d-q frame, ball screw or gearbox (eqs. 3–6').

Electrical (eq. 3) with the true parameters R = R_s + ΔR_s, L_d' = L_d + ΔL_d,
L_q' = L_q + ΔL_q, ψ' = ψ + Δψ (the Δ terms of eq. 3 are exactly what this gives when
expanded around the nominal values; eq. 3's printed sign of n_p ω ΔL_d i_d is taken as
the physical −n_p ω (L_d + ΔL_d) i_d):

    L_d' di_d/dt = u_d − R i_d + n_p ω L_q' i_q
    L_q' di_q/dt = u_q − R i_q − n_p ω L_d' i_d − n_p ω ψ'
    τ_m = 3/2 n_p i_q (ψ' + (L_d' − L_q') i_d)                                  (eq. 4)

Motion on the load side (eq. 6 linear, eq. 6' rotary), with r the transmission ratio
(load metres or radians per motor radian: r = lead/(2π N) for a ball screw, 1/N for a
gearbox), x_L = r·θ_m:

    J_eq ẍ_L = η τ_m / r − b_eq ẋ_L − k_eq x_L − f_eq f_L − F_c S_f(ẋ_L)
    J_eq = J_load + J_m / r²,   b_eq = b_load + b_m / r²

With `current_loop: true` the drive closes its own PI current loops (a CiA 402 drive in
cyclic synchronous torque mode): inputs i_q_ref, i_d_ref (A) instead of u_q, u_d; a PI per
axis, designed by the drive from its own motor data (IMC: K_p = L ω_c, K_i = R ω_c,
ω_c = 2π·current_bandwidth_hz), updated every integration sub-step (its own rate,
1/step_s). With `current_decoupling: true`, as servo drives do, each PI's output gets
the rotating frame's speed voltages fed forward from the measured currents and speed,
u_d += −n_p ω L_q' i_q, u_q += n_p ω (L_d' i_d + ψ'), so that each loop sees a decoupled
R–L load, and the voltage limit is shared d first: u_d within the limit, u_q within what
is left (the d current that keeps the magnet flux gets the voltage first); a PI's
integrator is held while its own axis is at the limit. With `false` (the default) the
drive is two plain PI loops: no feed-forward, the vector scaled down, keeping its
direction, both integrators held while it is at the limit; then, on a salient motor at
speed, n_p ω L_q' Δi_q pushes i_d aside and (L_d' − L_q')·i_d takes flux from the torque.

The inverter limits the voltage vector: |u_dq| <= u_dc/√3 (space-vector modulation,
linear range); a voltage-driven motor's command vector is scaled down, keeping its
direction, when longer.

Integrator: per sub-step, Crank–Nicolson (trapezoidal, A-stable, 2nd order) on the
2×2 linear current system with ω frozen — exact for the rotating-frame coupling
n_p ω L at any speed, solved in closed form; then the load speed implicit in the
viscous/Coulomb/spring terms with the new torque, then the position.
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant
from grc_hil.errors import ConfigError

P = ParamSpec
_TWO_PI = 2.0 * math.pi
_C120 = -0.5
_S120 = math.sqrt(3.0) / 2.0


class PMSM(PhysicalPlant):
    model = "pmsm"
    SUMMARY = "PMSM d-q model (eqs. 3-5) through a ball screw (eq. 6) or gearbox (eq. 6')"
    LOAD_UNIT = "N (ball screw) or N·m (gearbox) at the load"
    inputs = ("u_d", "u_q", "i_d_ref", "i_q_ref")
    outputs = (
        "position",
        "velocity",
        "i_a",
        "i_b",
        "i_c",
        "theta_e",
        "torque",
        "i_d",
        "i_q",
        "motor_velocity",
    )
    DEFAULT_STEP = 2.5e-4
    PARAMS = (
        P("n_p", "-", "pole pairs", check="int_pos"),
        P("R_s", "Ω", "stator resistance (nominal)"),
        P("L_d", "H", "d-axis inductance (nominal)"),
        P("L_q", "H", "q-axis inductance (nominal)"),
        P("psi", "Wb", "permanent-magnet flux linkage φ_m (nominal)"),
        P("dR_s", "Ω", "ΔR_s: true minus nominal resistance", 0.0, "any"),
        P("dL_d", "H", "ΔL_d", 0.0, "any"),
        P("dL_q", "H", "ΔL_q", 0.0, "any"),
        P("dpsi", "Wb", "Δφ_m", 0.0, "any"),
        P("J_m", "kg·m²", "rotor (+ gear input) inertia at the motor shaft"),
        P("b_m", "N·m·s/rad", "motor viscous friction", 0.0, "nonneg"),
        P(
            "transmission",
            "-",
            "ball_screw (linear load) or gearbox (rotary load)",
            "gearbox",
            ("ball_screw", "gearbox"),
        ),
        P("gear_ratio", "-", "gear ratio N = ω_motor/ω_screw (or ω_load)", 1.0),
        P("lead", "m/rev", "ball-screw lead (ball_screw only)", 0.01),
        P("efficiency", "-", "transmission efficiency η on the motor torque", 1.0, "frac"),
        P("J_load", "kg or kg·m²", "load mass (ball screw) or inertia (gearbox)", 0.0, "nonneg"),
        P("b_load", "N·s/m or N·m·s/rad", "load-side viscous damping", 0.0, "nonneg"),
        P("k_eq", "N/m or N·m/rad", "load-side spring k_eq (eq. 6)", 0.0, "nonneg"),
        P("f_eq", "-", "load coefficient f_eq multiplying the load f_L (eq. 6)", 1.0, "nonneg"),
        P("F_c", "N or N·m", "load-side Coulomb friction", 0.0, "nonneg"),
        P("v_s", "m/s or rad/s", "Coulomb smoothing speed (tanh(v/v_s))", 1e-3),
        P("u_dc", "V", "inverter DC-link voltage; |u_dq| <= u_dc/√3"),
        P("current_loop", "-", "the drive closes PI current loops (inputs i_q_ref, i_d_ref)", False, "bool"),
        P("current_bandwidth_hz", "Hz", "bandwidth of the drive's PI current loops", 800.0),
        P(
            "current_decoupling",
            "-",
            "the drive's current loops feed the speed voltages forward and limit u_d first",
            False,
            "bool",
        ),
    )
    INITIAL = (
        P("position", "m or rad", "load position", 0.0, "any"),
        P("velocity", "m/s or rad/s", "load velocity", 0.0, "any"),
        P("i_d", "A", "d current", 0.0, "any"),
        P("i_q", "A", "q current", 0.0, "any"),
        P("theta_m", "rad", "motor angle offset (electrical angle origin)", 0.0, "any"),
    )

    def _setup(self):
        p = self.p
        self.Rt = p["R_s"] + p["dR_s"]
        self.Ldt = p["L_d"] + p["dL_d"]
        self.Lqt = p["L_q"] + p["dL_q"]
        self.psit = p["psi"] + p["dpsi"]
        for name, v in (("dR_s", self.Rt), ("dL_d", self.Ldt), ("dL_q", self.Lqt), ("dpsi", self.psit)):
            if not v > 0:
                raise ConfigError(
                    self.source, f"plant.params.{name}", f"makes the true value {v:g} non-positive"
                )
        N = p["gear_ratio"]
        self.r = p["lead"] / (_TWO_PI * N) if p["transmission"] == "ball_screw" else 1.0 / N
        r = self.r
        self.M = p["J_load"] + p["J_m"] / (r * r)
        self.B = p["b_load"] + p["b_m"] / (r * r)
        self.u_lim = p["u_dc"] / math.sqrt(3.0)
        self.ud = self.uq = 0.0
        self.tau = 0.0
        self.cl = bool(p["current_loop"])
        self.decouple = bool(p["current_decoupling"])
        wc = 2.0 * math.pi * p["current_bandwidth_hz"]
        self.kp_d, self.ki_d = self.Ldt * wc, self.Rt * wc
        self.kp_q, self.ki_q = self.Lqt * wc, self.Rt * wc
        self.int_d = self.int_q = 0.0
        self.id_ref = self.iq_ref = 0.0
        # the per-step constants of _advance_v, once (its sub-step's coefficients derive from them)
        npp = p["n_p"]
        self._npp = npp
        self._eta_r = p["efficiency"] / r
        self._keq, self._feq, self._Fc, self._vs = p["k_eq"], p["f_eq"], p["F_c"], p["v_s"]
        self._kt = 1.5 * npp
        self._dL = self.Ldt - self.Lqt
        self._a11 = -self.Rt / self.Ldt
        self._a22 = -self.Rt / self.Lqt
        self._consts = (
            self.Ldt,
            self.Lqt,
            self.psit,
            npp,
            r,
            self.M,
            self.B,
            self._eta_r,
            self._keq,
            self._Fc,
            self._vs,
            self._kt,
            self._dL,
            self._a11,
            self._a22,
        )
        self._h: float | None = None  # the sub-step `_per_h` is for
        self._per_h: tuple[float, ...] = ()  # _advance_v's coefficients for the sub-step `_h`

    def fastest_rate(self):
        # electromechanical mode (CN handles the electrical self/rotation terms):
        # ω_em² = (1.5 n_p ψ)(n_p ψ)/(L_q J_m), plus a spring mode if any
        p = self.p
        kt = 1.5 * p["n_p"] * self.psit
        w_em = math.sqrt(kt * p["n_p"] * self.psit / (self.Lqt * p["J_m"]))
        w_k = math.sqrt(p["k_eq"] / self.M)
        return max(w_em, w_k)

    def _set_initial(self, init):
        self.x = init["position"]
        self.v = init["velocity"]
        self.i_d = init["i_d"]
        self.i_q = init["i_q"]
        self.th0 = init["theta_m"] - init["position"] / self.r

    def _set_inputs(self, c):
        if self.cl:
            self.id_ref = c.get("i_d_ref", self.id_ref)
            self.iq_ref = c.get("i_q_ref", self.iq_ref)
            return
        ud = c.get("u_d", self.ud)
        uq = c.get("u_q", self.uq)
        mag = math.hypot(ud, uq)
        if mag > self.u_lim:
            s = self.u_lim / mag
            ud *= s
            uq *= s
        self.ud, self.uq = ud, uq

    def _advance(self, n, h, sf):
        if self.cl:
            for _ in range(n):
                self._current_loop(h, sf)
                self._advance_v(1, h, sf)
            return
        self._advance_v(n, h, sf)

    def _current_loop(self, h, sf):
        """The drive's PI current loops, one update per sub-step (voltages held over it)."""
        ed = self.id_ref - self.i_d
        eq = self.iq_ref - self.i_q
        ud = self.kp_d * ed + self.int_d
        uq = self.kp_q * eq + self.int_q
        lim = self.u_lim * sf
        if self.decouple:
            we = self._npp * self.v / self.r
            ud -= we * self.Lqt * self.i_q
            uq += we * (self.Ldt * self.i_d + self.psit)
            if -lim <= ud <= lim:  # integrate only off the limit (anti-windup), per axis
                self.int_d += self.ki_d * ed * h
            else:
                ud = math.copysign(lim, ud)
            uq_max = math.sqrt(lim * lim - ud * ud)
            if -uq_max <= uq <= uq_max:
                self.int_q += self.ki_q * eq * h
            else:
                uq = math.copysign(uq_max, uq)
        else:
            mag = math.hypot(ud, uq)
            if mag > lim:
                s = lim / mag
                ud *= s
                uq *= s
            else:  # integrate only off the limit (anti-windup)
                self.int_d += self.ki_d * ed * h
                self.int_q += self.ki_q * eq * h
        # _advance_v multiplies by the supply factor: the drive's duty already compensates
        self.ud, self.uq = ud / sf if sf else ud, uq / sf if sf else uq

    def _advance_v(self, n, h, sf):
        Ld, Lq, psi, npp, r, M, B, eta_r, keq, Fc, vs, kt, dL, a11, a22 = self._consts
        ud, uq = self.ud * sf, self.uq * sf  # duty cycles against a fluctuating DC link
        if h != self._h:  # the sub-step's coefficients, once per sub-step length
            hh = 0.5 * h
            m11 = 1.0 - hh * a11
            m22 = 1.0 - hh * a22
            iM = 1.0 / M
            self._h = h
            self._per_h = (
                m11,
                m22,
                m11 * m22,
                1.0 + hh * a11,  # n11, n22: the explicit half of CN
                1.0 + hh * a22,
                hh * Lq / Ld,  # p = ω_e · this
                hh * Ld / Lq,  # q = ω_e · this
                h / Lq,
                h / Ld,
                h * psi / Lq,
                npp / r,
                eta_r * iM,
                B * iM,
                keq * iM,
                Fc * iM,
                1.0 / vs,
                Fc * iM / vs,
                (B + h * keq) * iM,
            )
        m11, m22, m11m22, n11, n22, pk, qk, hLq, hLd, hpsi, wk, etaM, BM, keqM, FcM, ivs, FcMvs, jac0 = (
            self._per_h
        )
        i_d, i_q, x, v = self.i_d, self.i_q, self.x, self.v
        fflM = self._feq * self.load_now * (1.0 / M)
        tanh = math.tanh
        c1 = hLd * ud
        c2 = hLq * uq
        for _ in range(n):
            we = wk * v  # electrical speed n_p ω
            # eq. 3, Crank–Nicolson: (I − h/2 A) i⁺ = (I + h/2 A) i + h c
            p = pk * we
            q = qk * we
            r1 = n11 * i_d + p * i_q + c1
            r2 = n22 * i_q - q * i_d + c2 - hpsi * we
            idet = 1.0 / (m11m22 + p * q)
            i_d = (r1 * m22 + p * r2) * idet
            i_q = (m11 * r2 - q * r1) * idet
            tau = kt * i_q * (psi + dL * i_d)  # eq. 4
            # eq. 6 / 6': implicit in damping, spring and smoothed Coulomb friction
            s = tanh(v * ivs)
            f = etaM * tau - BM * v - keqM * x - fflM - FcM * s
            v += h * f / (1.0 + h * (jac0 + FcMvs * (1.0 - s * s)))
            x += h * v
        self.i_d, self.i_q, self.x, self.v = i_d, i_q, x, v
        self.tau = kt * i_q * (psi + dL * i_d)

    def electrical_angle(self) -> float:
        return (self.p["n_p"] * (self.th0 + self.x / self.r)) % _TWO_PI

    def _values(self):
        the = (self._npp * (self.th0 + self.x / self.r)) % _TWO_PI  # electrical_angle()
        c, s = math.cos(the), math.sin(the)
        i_d, i_q = self.i_d, self.i_q
        # inverse Park (amplitude invariant, matching the 3/2 of eq. 4)
        i_a = i_d * c - i_q * s
        cb = c * _C120 + s * _S120  # cos(θe − 2π/3)
        sb = s * _C120 - c * _S120  # sin(θe − 2π/3)
        i_b = i_d * cb - i_q * sb
        return {
            "position": self.x,
            "velocity": self.v,
            "i_a": i_a,
            "i_b": i_b,
            "i_c": -i_a - i_b,
            "theta_e": the,
            "torque": self._kt * i_q * (self.psit + self._dL * i_d),  # eq. 4
            "i_d": i_d,
            "i_q": i_q,
            "motor_velocity": self.v / self.r,
        }
