"""Valve-controlled hydraulic motor with spool dynamics, optionally driving a wheel (eqs. 11–14).

    τ_v W ẋ_v + W x_v = K_v u,  |x_v| <= x_v_max                                (eq. 11)
    Q = C_d W x_v √((P_s − P_r − sign(x_v) P_l)/ρ)                               (eq. 12)
    V/(2β_e) Ṗ_l = Q − D ω − C_t P_l                                             (eq. 13)
    J_eq θ̈ = P_l D − b ω − τ_c S_f(ω) − τ_L,   S_f = tanh(ω/ω_s)                (eq. 14)

With `spool_loop: true` the valve's onboard electronics close the spool position loop in
place of eq. 11 (equations in grc_hil/emulation/plants/spool.py): the ±u_max command is
the set-point x_ref = clip(K_v u / W, ±x_v_max) (eq. 11's steady state, so K_v keeps its
meaning), followed by a PD loop of `spool_bandwidth_hz` and `spool_damping` on a spool of
`spool_mass` driven with at most `spool_force_max`, updated every sub-step, its stops
`spool_overtravel` beyond ±x_v_max (the ports are fully open from x_v_max on); `tau_v`
is not used then.

θ, ω are the MOTOR shaft angle and speed (outputs position, velocity); the wheel speed
ω/N is output as wheel_velocity. The return pressure enters eq. 12 as P_s − P_r (eq. 12
is the P_r = 0 case). The chamber pressures are reported as a symmetric pair around the
valve's mean: p_a = P_r + (P_s − P_r + P_l)/2, p_b = P_r + (P_s − P_r − P_l)/2, so that
p_a − p_b = P_l and both stay within [P_r, P_s] while |P_l| <= P_s − P_r; a relief
valve caps |P_l| at p_relief − P_r.

Vehicle wheel (Experiment 2): with vehicle_mass > 0 the motor drives a wheel of
wheel_radius through gear_ratio N; the vehicle mass is shared equally by the
`driven_wheels` driven wheels (no slip, rigid drivetrain), so each motor sees
J_eq = J + m r²/(n N²) and a rolling resistance c_rr m g r/(n N) acting as a Coulomb
torque (it opposes the motion, it does not push the vehicle at rest). A `load` is an
extra torque at the motor shaft against positive rotation (grade, drawbar pull).

Integrator: the spool is integrated exactly (exponential of the first-order lag under
the ZOH input; with spool_loop, the spool mass under the electronics' held force); P_l is linearly implicit in itself (the self-Jacobian (2β/V)(C_t + K_c)
carries the stiff orifice and leakage terms); ω is implicit in viscous and Coulomb
friction with the new P_l; θ last (symplectic in the P_l↔ω spring, which needs h·ω_h < 2,
ω_h² = 2β D²/(V J_eq); the default step is chosen from it).
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.hydraulic_cylinder import _ssqrt
from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant
from grc_hil.emulation.plants.spool import SPOOL_PARAMS, SpoolLoop
from grc_hil.errors import ConfigError

P = ParamSpec
G0 = 9.80665


class HydraulicMotor(PhysicalPlant):
    model = "hydraulic_motor"
    SUMMARY = "valve-controlled hydraulic motor with spool dynamics, optional wheel (eqs. 11-14)"
    LOAD_UNIT = "N·m at the motor shaft against positive rotation"
    inputs = ("valve",)
    outputs = ("position", "velocity", "wheel_velocity", "p_a", "p_b", "p_s", "p_l", "spool")
    DEFAULT_STEP = 2.5e-4
    PARAMS = (
        P("D", "m³/rad", "motor volumetric displacement D_eh"),
        P("V", "m³", "oil volume of one motor side, lines included"),
        P("beta_e", "Pa", "effective bulk modulus β_e"),
        P("P_s", "Pa", "supply pressure"),
        P("P_r", "Pa", "return pressure", 0.0, "nonneg"),
        P("C_d", "-", "discharge coefficient", 0.61),
        P("rho", "kg/m³", "oil density ρ", 860.0),
        P("W", "m", "spool area gradient W (≈ π·spool diameter for a full port)"),
        P("tau_v", "s", "spool time constant τ_v (eq. 11; not used with spool_loop)"),
        P("K_v", "m²/V", "valve gain K_v (steady x_v = K_v u / W)"),
        P("x_v_max", "m", "spool travel limit"),
        P("u_max", "V", "valve input range ±u_max"),
        P("C_t", "m³/(s·Pa)", "leakage coefficient C_t", 0.0, "nonneg"),
        P("J", "kg·m²", "motor + gear inertia at the motor shaft"),
        P("b", "N·m·s/rad", "viscous damping b_eh", 0.0, "nonneg"),
        P("tau_c", "N·m", "Coulomb friction torque of motor and gear", 0.0, "nonneg"),
        P("omega_s", "rad/s", "Coulomb smoothing speed", 0.05),
        P("gear_ratio", "-", "gear ratio N = ω_motor/ω_wheel", 1.0),
        P("wheel_radius", "m", "wheel radius r", 1.0),
        P("vehicle_mass", "kg", "vehicle mass m (0 = no vehicle)", 0.0, "nonneg"),
        P("driven_wheels", "-", "driven wheels sharing the vehicle mass", 4, "int_pos"),
        P("rolling_coeff", "-", "rolling resistance coefficient c_rr", 0.0, "nonneg"),
        P("dp_lam", "Pa", "laminar region of the orifice root", 1e4),
        P("p_relief", "Pa", "relief pressure (0 = 1.1·P_s)", 0.0, "nonneg"),
    ) + SPOOL_PARAMS
    INITIAL = (
        P("position", "rad", "motor angle", 0.0, "any"),
        P("velocity", "rad/s", "motor speed", 0.0, "any"),
        P("p_l", "Pa", "load pressure P_l", 0.0, "any"),
        P("spool", "m", "spool position x_v", 0.0, "any"),
    )

    def _setup(self):
        p, src = self.p, self.source
        if p["P_r"] >= p["P_s"]:
            raise ConfigError(src, "plant.params.P_r", f"must be below P_s ({p['P_s']:g} Pa)")
        self.prel = p["p_relief"] or 1.1 * p["P_s"]
        if self.prel <= p["P_s"]:
            raise ConfigError(src, "plant.params.p_relief", "must be above P_s")
        N, n = p["gear_ratio"], p["driven_wheels"]
        mw = p["vehicle_mass"] / n
        rw = p["wheel_radius"]
        self.N = N
        self.Jeq = p["J"] + mw * rw * rw / (N * N)
        self.tauc = p["tau_c"] + p["rolling_coeff"] * mw * G0 * rw / N
        self.Plmax = self.prel - p["P_r"]
        self.sq_lam = math.sqrt(p["dp_lam"])
        self.u = 0.0
        self.Ps = p["P_s"]
        self.loop = bool(p["spool_loop"])
        self.spool_loop = SpoolLoop(p, src)

    def default_step(self):
        h = super().default_step()
        return min(h, self.spool_loop.longest_step()) if self.loop else h

    def fastest_rate(self):
        p = self.p
        w_h = math.sqrt(2.0 * p["beta_e"] * p["D"] ** 2 / (p["V"] * self.Jeq))
        return w_h

    def _set_initial(self, init):
        self.th = init["position"]
        self.w = init["velocity"]
        self.Pl = init["p_l"]
        self.xv = init["spool"]
        self.vv = 0.0
        if abs(self.xv) > self.p["x_v_max"]:
            raise ConfigError(self.source, "plant.initial.spool", "outside ±x_v_max")
        if self.loop:
            self.spool_loop.check_rate(self.step_s)

    def _set_inputs(self, c):
        um = self.p["u_max"]
        u = c.get("valve", self.u)
        self.u = um if u > um else (-um if u < -um else u)

    def _advance(self, n, h, sf):
        p = self.p
        D, kP = p["D"], 2.0 * p["beta_e"] / p["V"]
        Ct, J, b, tc, ws = p["C_t"], self.Jeq, p["b"], self.tauc, p["omega_s"]
        xvm = p["x_v_max"]
        Ps = p["P_s"] * sf
        self.Ps = Ps
        dP = Ps - p["P_r"]
        cq = p["C_d"] * p["W"] / math.sqrt(p["rho"])
        dl, sq = p["dp_lam"], self.sq_lam
        Plm = self.Plmax
        xss = p["K_v"] * self.u / p["W"]  # eq. 11 steady state, or the spool set-point
        loop = self.loop
        if loop:  # the electronics' PD loop (spool.py)
            spool = self.spool_loop.advance
            xss = xvm if xss > xvm else (-xvm if xss < -xvm else xss)
        else:
            ea = math.exp(-h / p["tau_v"])
        th, w, Pl, xv, vv = self.th, self.w, self.Pl, self.xv, self.vv
        fl = self.load_now
        tanh = math.tanh
        ss = _ssqrt
        for _ in range(n):
            if loop:
                xv, vv = spool(xv, vv, xss, h)
            else:
                xv = xss + (xv - xss) * ea  # eq. 11, exact for ZOH u
                # the travel ends at full opening
                xv = xvm if xv > xvm else (-xvm if xv < -xvm else xv)
            xo = xvm if xv > xvm else (-xvm if xv < -xvm else xv)  # fully open from x_v_max on
            # eq. 12-13: linearly implicit in P_l
            if xo >= 0.0:
                r, d = ss(dP - Pl, dl, sq)
                q, dq = cq * xo * r, -cq * xo * d
            else:
                r, d = ss(dP + Pl, dl, sq)
                q, dq = cq * xo * r, cq * xo * d
            f = kP * (q - D * w - Ct * Pl)
            Pl += h * f / (1.0 + h * kP * (Ct - dq))
            if Pl > Plm:
                Pl = Plm
            elif Pl < -Plm:
                Pl = -Plm
            # eq. 14 with the new P_l, implicit in friction
            s = tanh(w / ws)
            f = (D * Pl - b * w - tc * s - fl) / J
            w += h * f / (1.0 + h * (b + tc * (1.0 - s * s) / ws) / J)
            th += h * w
        self.th, self.w, self.Pl, self.xv, self.vv = th, w, Pl, xv, vv

    def _values(self):
        Pr = self.p["P_r"]
        half = 0.5 * (self.Ps - Pr)
        return {
            "position": self.th,
            "velocity": self.w,
            "wheel_velocity": self.w / self.N,
            "p_a": Pr + half + 0.5 * self.Pl,
            "p_b": Pr + half - 0.5 * self.Pl,
            "p_s": self.Ps,
            "p_l": self.Pl,
            "spool": self.xv,
        }
