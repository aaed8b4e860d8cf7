"""Pneumatic cylinder with a proportional 5/3 valve (eqs. 15–16), with or without spool lag.

    ṁ1 = g1,  ṁ2 = g2                                                          (eq. 15)
    K R T ṁ1 = K P1 A1 ẋ + V1 Ṗ1,     V1 = V_d1 + A1 (L/2 + x)
    K R T ṁ2 = −K P2 A2 ẋ + V2 Ṗ2,    V2 = V_d2 + A2 (L/2 − x)
    m ẍ = P1 A1 − P2 A2 − p_atm (A1 − A2) − b ẋ − F_c S_f(ẋ) − f_L

x is measured from mid-stroke (the paper's x_0 + x_L with x_0 = L/2), the rod side
(area A2 = A1 − rod area) has the atmosphere on the rod's cross-section.

Valve command: 0..10 V centred at u_center = 5 V (as on Festo MPYE-type valves); the
normalised opening is s = clip((u − u_center)/u_span, −1, 1); s > 0 connects supply →
chamber 1 and chamber 2 → exhaust, s < 0 the reverse, each land with area s·area_max.

Flow models (`flow_model`):

* `iso6358` (default): the sonic/subsonic orifice of ISO 6358 with critical pressure
  ratio b = 0.528: ṁ = C_d A p_up √(k/(R T)) (2/(k+1))^((k+1)/(2(k−1))) · φ(p_dn/p_up),
  φ = 1 when choked (ratio <= b), φ = √(1 − ((ratio − b)/(1 − b))²) when subsonic;
  linear in the last `w_lam` of the subsonic range so the slope at equal pressures is
  finite. It is right in both flow directions and for choked flow, which eq. 16 is not.
* `eq16`: eq. 16 as printed, g1 = √(P_s − P1)(c11 s + c12 s²) into chamber 1 and
  g2 = √(P2 − p_atm)(c21 s + c22 s²) out of chamber 2 (ṁ2 = −g2), s the normalised
  opening. It is the identified fit of Ren et al.: its pressure differences do not swap
  with the sign of s, so for s < 0 it only holds near the operating point it was fitted
  at. Kept so that a profile can reproduce the paper's model exactly.

`pneumatic_cylinder_valve` (PDA with valve dynamics, Table 1) puts the first-order spool
of eq. 11 in front: τ_v ẋ_v + x_v = K_v u' (u' = u − u_center), |x_v| <= x_v_max, and the
opening is s = x_v/x_v_max; output `spool` is x_v (m).

With `spool_loop: true` the valve's onboard electronics close the spool loop instead
(grc_hil/emulation/plants/spool.py has the equations): the 0–10 V command is the spool
position set-point x_ref = clip(K_v (u − u_center), ±x_v_max) (the Festo MPYE
convention: 5 V centred, 0 and 10 V full opening either way); a PD loop updated every
sub-step, tuned for `spool_bandwidth_hz` with damping `spool_damping`, drives a spool of
`spool_mass` with at most `spool_force_max`, the stops `spool_overtravel` beyond ±x_v_max
(the opening is full from x_v_max on). `valve_tau` is not used then. A profile in cascade form (`closed_by_device: x4`) writes GRC's Sat(u2),
the x4 reference W·x_v, to it as that set-point.

Integrator: semi-implicit Euler. Each chamber pressure is linearly implicit in itself:
filling a dead volume of a few cm³ through the valve has time constants of microseconds,
which explicit schemes cannot take at useful steps; only the damping part of the
self-Jacobian is used. The velocity follows with the new pressures, implicit in friction,
then the position: the pneumatic spring (ω_n² = K A²(P1/V1 + P2/V2)/m) is integrated
symplectically, with the default step chosen from its value at the stroke end.
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant
from grc_hil.emulation.plants.spool import SPOOL_PARAMS, SpoolLoop
from grc_hil.errors import ConfigError

P = ParamSpec


def orifice(pu: float, pd: float, cm: float, b: float, wl: float, kl: float) -> tuple[float, float, float]:
    """ISO 6358 mass flow from node u to node d (negative when pd > pu) through a
    conductance cm = C_d·A·√(k/(R T))·(2/(k+1))^((k+1)/(2(k−1))) (kg/(s·Pa)).
    Returns (ṁ, ∂ṁ/∂pu, ∂ṁ/∂pd)."""
    sign = 1.0
    if pu < pd:
        pu, pd, sign = pd, pu, -1.0
    r = pd / pu
    if r <= b:
        return (cm * pu, cm, 0.0) if sign > 0 else (-cm * pu, 0.0, -cm)
    w = 1.0 - (r - b) / (1.0 - b)  # 1 at the critical ratio, 0 at equal pressures
    if w < wl:
        phi, dphi = kl * w, kl
    else:
        phi = math.sqrt(w * (2.0 - w))
        dphi = (1.0 - w) / phi
    # dw/dpd = −1/((1−b) pu),  dw/dpu = pd/((1−b) pu²)
    g = cm * dphi / (1.0 - b)
    if sign > 0:
        return cm * pu * phi, cm * phi + g * r, -g
    # swapped: the flow runs d → u; derivatives w.r.t. the caller's (u, d)
    return -cm * pu * phi, g, -(cm * phi + g * r)


class PneumaticCylinder(PhysicalPlant):
    model = "pneumatic_cylinder"
    SUMMARY = "pneumatic cylinder with a proportional valve, no valve dynamics (eqs. 15-16)"
    LOAD_UNIT = "N against positive motion"
    inputs = ("valve",)
    outputs: tuple[str, ...] = ("position", "velocity", "acceleration", "p_a", "p_b", "p_s")
    DEFAULT_STEP = 2.5e-4
    VALVE = False
    LOOP = False
    # spool state (position, velocity); only the valve variant moves it
    _xss = 0.0
    xv = 0.0
    vv = 0.0
    spool_loop: SpoolLoop  # the valve variant's electronics (spool_loop: true)
    PARAMS: tuple[ParamSpec, ...] = (
        P("bore", "m", "piston diameter (A1 = π bore²/4)"),
        P("rod", "m", "rod diameter (A2 = A1 − π rod²/4)", 0.0, "nonneg"),
        P("stroke", "m", "stroke L; x in ±L/2 about mid-stroke"),
        P("V_d1", "m³", "dead volume of chamber 1 (ports, lines)"),
        P("V_d2", "m³", "dead volume of chamber 2 (ports, lines)"),
        P("P_s", "Pa", "supply pressure (absolute)"),
        P("p_atm", "Pa", "atmospheric pressure p_0", 101325.0),
        P("kappa", "-", "polytropic exponent K_p (1.4 adiabatic, 1.2-1.3 polytropic)", 1.4),
        P("R", "J/(kg·K)", "gas constant R_p", 287.0),
        P("T", "K", "air temperature T_p", 293.15),
        P("flow_model", "-", "iso6358 or eq16", "iso6358", ("iso6358", "eq16")),
        P("C_d", "-", "discharge coefficient (iso6358)", 0.8),
        P("area_max", "m²", "orifice area of one land at full opening (iso6358)", 1e-5),
        P("b_crit", "-", "critical pressure ratio (iso6358)", 0.528, "frac"),
        P("w_lam", "-", "linear part of the subsonic range near equal pressures (iso6358)", 0.01, "frac"),
        P("c11", "kg/(s·√Pa)", "eq. 16 coefficient of s in g1", 0.0, "any"),
        P("c12", "kg/(s·√Pa)", "eq. 16 coefficient of s² in g1", 0.0, "any"),
        P("c21", "kg/(s·√Pa)", "eq. 16 coefficient of s in g2", 0.0, "any"),
        P("c22", "kg/(s·√Pa)", "eq. 16 coefficient of s² in g2", 0.0, "any"),
        P("u_center", "V", "valve neutral command", 5.0, "any"),
        P("u_span", "V", "command from neutral to full opening", 5.0),
        P("u_min", "V", "lowest accepted command", 0.0, "any"),
        P("u_max", "V", "highest accepted command", 10.0, "any"),
        P("m", "kg", "payload + piston mass J_p"),
        P("b", "N·s/m", "viscous friction", 0.0, "nonneg"),
        P("F_c", "N", "Coulomb friction", 0.0, "nonneg"),
        P("v_s", "m/s", "Coulomb smoothing speed (tanh(v/v_s))", 1e-3),
        P("p_floor", "Pa", "lowest chamber pressure the model allows (numerical floor)", 1e3),
    )
    INITIAL: tuple[ParamSpec, ...] = (
        P("position", "m", "piston position from mid-stroke", 0.0, "any"),
        P("velocity", "m/s", "piston velocity", 0.0, "any"),
        P("p_a", "Pa", "chamber 1 pressure (0 = balanced at the initial position)", 0.0, "nonneg"),
        P("p_b", "Pa", "chamber 2 pressure (0 = balanced)", 0.0, "nonneg"),
    )

    def _setup(self):
        p, src = self.p, self.source
        self.A1 = math.pi * p["bore"] ** 2 / 4.0
        self.A2 = self.A1 - math.pi * p["rod"] ** 2 / 4.0
        if not self.A2 > 0:
            raise ConfigError(src, "plant.params.rod", "must be smaller than the bore")
        if p["P_s"] <= p["p_atm"]:
            raise ConfigError(src, "plant.params.P_s", "must be above p_atm (absolute pressures)")
        if p["u_max"] <= p["u_min"]:
            raise ConfigError(src, "plant.params.u_max", "must be above u_min")
        if p["flow_model"] == "eq16" and not any(p[k] for k in ("c11", "c12", "c21", "c22")):
            raise ConfigError(src, "plant.params.c11", "flow_model eq16 needs c11, c12, c21, c22")
        k = p["kappa"]
        if k <= 1.0:
            raise ConfigError(src, "plant.params.kappa", "must be > 1")
        # choked-flow conductance of one land at full opening (kg/(s·Pa))
        self.cm = (
            p["C_d"]
            * p["area_max"]
            * math.sqrt(k / (p["R"] * p["T"]))
            * (2.0 / (k + 1.0)) ** ((k + 1.0) / (2.0 * (k - 1.0)))
        )
        wl = p["w_lam"]
        self.kl = math.sqrt((2.0 - wl) / wl)
        self.xmax = 0.5 * p["stroke"]
        self.u = p["u_center"]
        self.s = 0.0
        self.acc = 0.0
        self.Ps = p["P_s"]

    def fastest_rate(self):
        p = self.p
        A1, A2 = self.A1, self.A2
        Vmin1, Vmin2 = p["V_d1"], p["V_d2"]
        V1f = p["V_d1"] + A1 * p["stroke"]
        V2f = p["V_d2"] + A2 * p["stroke"]
        k, Ps = p["kappa"], p["P_s"]
        w1 = k * Ps * (A1 * A1 / Vmin1 + A2 * A2 / V2f) / p["m"]
        w2 = k * Ps * (A1 * A1 / V1f + A2 * A2 / Vmin2) / p["m"]
        return math.sqrt(max(w1, w2))

    def _set_initial(self, init):
        p = self.p
        self.x, self.v = init["position"], init["velocity"]
        if abs(self.x) > self.xmax:
            raise ConfigError(self.source, "plant.initial.position", f"outside ±stroke/2 = ±{self.xmax:g} m")
        # default: chamber 2 at the mean pressure, chamber 1 balancing the constant load
        pb = init["p_b"] or 0.5 * (p["P_s"] + p["p_atm"])
        pa = init["p_a"] or (
            (pb * self.A2 + p["p_atm"] * (self.A1 - self.A2) + self.load.value(0.0)) / self.A1
        )
        self.P1 = min(max(pa, p["p_atm"]), p["P_s"])
        self.P2 = pb

    def _opening(self, u: float) -> float:
        p = self.p
        s = (u - p["u_center"]) / p["u_span"]
        return 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)

    def _set_inputs(self, c):
        p = self.p
        u = c.get("valve", self.u)
        self.u = p["u_max"] if u > p["u_max"] else (p["u_min"] if u < p["u_min"] else u)
        self.s = self._opening(self.u)

    def _advance(self, n, h, sf):
        p = self.p
        A1, A2, Ad = self.A1, self.A2, self.A1 - self.A2
        Vd1, Vd2, L2 = p["V_d1"], p["V_d2"], self.xmax
        k, KRT = p["kappa"], p["kappa"] * p["R"] * p["T"]
        Ps = p["P_s"] * sf
        self.Ps = Ps
        p0, pfl = p["p_atm"], p["p_floor"]
        m, b, Fc, vs = p["m"], p["b"], p["F_c"], p["v_s"]
        iso = p["flow_model"] == "iso6358"
        cm, bc, wl, kl = self.cm, p["b_crit"], p["w_lam"], self.kl
        c11, c12, c21, c22 = p["c11"], p["c12"], p["c21"], p["c22"]
        x, v, P1, P2 = self.x, self.v, self.P1, self.P2
        fl = self.load_now
        tanh = math.tanh
        ori = orifice
        valve = self.VALVE
        loop = self.LOOP
        if valve:
            xss, xvm = self._xss, p["x_v_max"]
            xv, vv = self.xv, self.vv
            if loop:  # the electronics' PD loop (spool.py)
                spool = self.spool_loop.advance
            else:
                ea = math.exp(-h / p["valve_tau"])
        s = self.s
        for _ in range(n):
            if valve:
                if loop:
                    xv, vv = spool(xv, vv, xss, h)
                else:
                    xv = xss + (xv - xss) * ea  # eq. 11 form, exact for ZOH u
                    # the travel ends at full opening
                    xv = xvm if xv > xvm else (-xvm if xv < -xvm else xv)
                s = xv / xvm
                if s > 1.0:  # ports fully open beyond x_v_max (overtravel)
                    s = 1.0
                elif s < -1.0:
                    s = -1.0
            # mass flows into the chambers and their slopes w.r.t. the chamber pressure
            if iso:
                if s >= 0.0:
                    m1, _, dm1 = ori(Ps, P1, cm * s, bc, wl, kl)  # supply → 1
                    m2, dm2, _ = ori(P2, p0, cm * s, bc, wl, kl)  # 2 → exhaust
                    m2, dm2 = -m2, -dm2
                else:
                    m1, dm1, _ = ori(P1, p0, -cm * s, bc, wl, kl)  # 1 → exhaust
                    m1, dm1 = -m1, -dm1
                    m2, _, dm2 = ori(Ps, P2, -cm * s, bc, wl, kl)  # supply → 2
            else:
                # eq. 16 as printed (see the module docstring for its range of validity)
                a1 = c11 * s + c12 * s * s
                a2 = c21 * s + c22 * s * s
                d = Ps - P1
                r1 = math.sqrt(d) if d > 0.0 else -math.sqrt(-d)
                d = P2 - p0
                r2 = math.sqrt(d) if d > 0.0 else -math.sqrt(-d)
                m1 = r1 * a1
                m2 = -r2 * a2
                # slopes of the roots, kept finite at equal pressures (+1 √Pa)
                dm1 = -0.5 * a1 / (abs(r1) + 1.0)
                dm2 = -0.5 * a2 / (abs(r2) + 1.0)
            # eq. 15: V Ṗ = K R T ṁ ∓ K P A ẋ, linearly implicit in the own pressure
            V1 = Vd1 + A1 * (L2 + x)
            V2 = Vd2 + A2 * (L2 - x)
            f1 = (KRT * m1 - k * P1 * A1 * v) / V1
            j1 = (KRT * dm1 - k * A1 * v) / V1
            f2 = (KRT * m2 + k * P2 * A2 * v) / V2
            j2 = (KRT * dm2 + k * A2 * v) / V2
            P1 += h * f1 / (1.0 - h * (j1 if j1 < 0.0 else 0.0))
            P2 += h * f2 / (1.0 - h * (j2 if j2 < 0.0 else 0.0))
            if P1 < pfl:
                P1 = pfl
            if P2 < pfl:
                P2 = pfl
            # motion with the new pressures, implicit in friction
            sv = tanh(v / vs)
            f = (P1 * A1 - P2 * A2 - p0 * Ad - b * v - Fc * sv - fl) / m
            v += h * f / (1.0 + h * (b + Fc * (1.0 - sv * sv) / vs) / m)
            x += h * v
            if x > L2:
                x = L2
                if v > 0.0:
                    v = 0.0
            elif x < -L2:
                x = -L2
                if v < 0.0:
                    v = 0.0
        if valve:
            self.xv, self.vv = xv, vv
        self.x, self.v, self.P1, self.P2 = x, v, P1, P2
        # acceleration now (force balance at the end of the step)
        f = P1 * A1 - P2 * A2 - p0 * Ad - b * v - Fc * tanh(v / vs) - fl
        if (x >= L2 and f > 0) or (x <= -L2 and f < 0):
            f = 0.0
        self.acc = f / m

    def _values(self):
        return {
            "position": self.x,
            "velocity": self.v,
            "acceleration": self.acc,
            "p_a": self.P1,
            "p_b": self.P2,
            "p_s": self.Ps,
        }


class PneumaticCylinderValve(PneumaticCylinder):
    model = "pneumatic_cylinder_valve"
    SUMMARY = "pneumatic cylinder with first-order spool dynamics in front (eqs. 11, 15-16)"
    outputs = PneumaticCylinder.outputs + ("spool",)
    VALVE = True
    PARAMS = (
        PneumaticCylinder.PARAMS
        + (
            P("valve_tau", "s", "spool time constant τ_v (eq. 11; not used with spool_loop)"),
            P("x_v_max", "m", "spool travel at full opening (and travel limit)"),
            P(
                "K_v",
                "m/V",
                "spool gain: steady x_v = K_v (u − u_center) (0 = x_v_max/u_span)",
                0.0,
                "nonneg",
            ),
        )
        + SPOOL_PARAMS
    )
    INITIAL = PneumaticCylinder.INITIAL + (P("spool", "m", "spool position", 0.0, "any"),)

    def _setup(self):
        super()._setup()
        p = self.p
        self.kv = p["K_v"] or p["x_v_max"] / p["u_span"]
        self._xss = 0.0
        self.LOOP = bool(p["spool_loop"])
        self.spool_loop = SpoolLoop(p, self.source)

    def default_step(self):
        h = super().default_step()
        return min(h, self.spool_loop.longest_step()) if self.LOOP else h

    def _set_initial(self, init):
        super()._set_initial(init)
        self.xv = init["spool"]
        self.vv = 0.0
        if abs(self.xv) > self.p["x_v_max"]:
            raise ConfigError(self.source, "plant.initial.spool", "outside ±x_v_max")
        if self.LOOP:
            self.spool_loop.check_rate(self.step_s)

    def _set_inputs(self, c):
        super()._set_inputs(c)
        # eq. 11's steady spool, or the electronics' set-point: K_v u' within the travel
        x = self.kv * (self.u - self.p["u_center"])
        if self.LOOP:
            xvm = self.p["x_v_max"]
            x = xvm if x > xvm else (-xvm if x < -xvm else x)
        self._xss = x

    def _values(self):
        d = super()._values()
        d["spool"] = self.xv
        return d
