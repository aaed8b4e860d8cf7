"""Valve-controlled double-rod hydraulic cylinder without valve dynamics (eqs. 7–10).

    V1/β_e Ṗ1 = −A ẋ − C_t P_l + Q1,   V1 = V0 + A x                         (eq. 7)
    V2/β_e Ṗ2 =  A ẋ + C_t P_l − Q2,   V2 = V0 − A x
    Q1 = k_u u [s(u) √(P_s − P1) + s(−u) √(P1 − P_r)]                        (eq. 8, 9)
    Q2 = k_u u [s(u) √(P2 − P_r) + s(−u) √(P_s − P2)]
    m ẍ = A P_l − b ẋ − A_f S_f(ẋ) − f_L,   S_f = tanh(ẋ/v_s)                (eq. 10)

u is the valve command in volts (±u_max, clipped); the high-response valve follows it
without lag (Remark 1). k_u comes from the rated flow: k_u = Q_N/(u_max·√Δp_N), or is
given directly. √ is a signed root, √d = sign(d)·√|d|, so a pressure difference that
reverses (a chamber above P_s under an overrunning load) reverses the flow instead of
producing a NaN; below |d| = dp_lam it turns linear (laminar), which bounds its slope.
Pressures are kept within [p_min, p_relief]: p_min is the cavitation floor, p_relief a
relief valve on each chamber. End stops at ±stroke/2 are inelastic.

Integrator: semi-implicit Euler. Each chamber pressure is linearly implicit in itself
(its self-Jacobian (β/V)(C_t + ∂Q/∂P) gives time constants well under 1 ms near
ΔP → 0 and at the stroke ends, stable at any step), computed with the current
velocity; then the velocity, implicit in viscous and Coulomb friction, with the new
pressures; then the position. The v↔P hydraulic spring is thus integrated
symplectically (no artificial damping of the hydraulic resonance); that needs
h·ω_h < 2, with ω_h² = β A²(1/V1 + 1/V2)/m taken at the stroke end: the default step
is chosen from it and a larger `step_s` is refused.
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant
from grc_hil.errors import ConfigError

P = ParamSpec


def _ssqrt(d: float, dl: float, sq: float) -> tuple[float, float]:
    """Signed square root with a laminar region |d| < dl: value and derivative."""
    if d >= dl:
        r = math.sqrt(d)
        return r, 0.5 / r
    if d <= -dl:
        r = math.sqrt(-d)
        return -r, 0.5 / r
    return d / sq, 1.0 / sq


class HydraulicCylinder(PhysicalPlant):
    model = "hydraulic_cylinder"
    SUMMARY = "valve-controlled double-rod hydraulic cylinder, no valve dynamics (eqs. 7-10)"
    LOAD_UNIT = "N against positive motion"
    inputs = ("valve",)
    outputs = ("position", "velocity", "p_a", "p_b", "p_s", "p_l")
    DEFAULT_STEP = 2.5e-4
    PARAMS = (
        P("A", "m²", "piston (annulus) area of each side, D_h in eq. 10"),
        P("stroke", "m", "stroke; the piston travels in ±stroke/2 about mid-stroke"),
        P("V0", "m³", "chamber volume at mid-stroke, lines included"),
        P("beta_e", "Pa", "effective bulk modulus β_e"),
        P("P_s", "Pa", "supply pressure"),
        P("P_r", "Pa", "return pressure", 0.0, "nonneg"),
        P("k_u", "m³/(s·V·√Pa)", "valve flow gain k_u (0 = derive from q_rated, dp_rated)", 0.0, "nonneg"),
        P("q_rated", "m³/s", "rated flow at u_max and dp_rated per land", 0.0, "nonneg"),
        P("dp_rated", "Pa", "pressure drop per land at which q_rated is given", 3.5e6),
        P("u_max", "V", "valve input range ±u_max"),
        P("C_t", "m³/(s·Pa)", "internal leakage coefficient C_t", 0.0, "nonneg"),
        P("m", "kg", "moving mass J_h (piston, rod, load)"),
        P("b", "N·s/m", "viscous friction b_h", 0.0, "nonneg"),
        P("F_c", "N", "Coulomb friction amplitude A_f", 0.0, "nonneg"),
        P("v_s", "m/s", "Coulomb smoothing speed (S_f = tanh(v/v_s))", 1e-3),
        P("dp_lam", "Pa", "laminar region of the orifice root", 1e4),
        P("p_min", "Pa", "cavitation floor of the chamber pressures", 1e4, "nonneg"),
        P("p_relief", "Pa", "relief pressure of the chambers (0 = 1.1·P_s)", 0.0, "nonneg"),
    )
    INITIAL = (
        P("position", "m", "piston position from mid-stroke", 0.0, "any"),
        P("velocity", "m/s", "piston velocity", 0.0, "any"),
        P("p_a", "Pa", "chamber 1 pressure (0 = (P_s+P_r)/2)", 0.0, "nonneg"),
        P("p_b", "Pa", "chamber 2 pressure (0 = (P_s+P_r)/2)", 0.0, "nonneg"),
    )

    def _setup(self):
        p, src = self.p, self.source
        if p["k_u"] > 0:
            self.ku = p["k_u"]
        elif p["q_rated"] > 0:
            self.ku = p["q_rated"] / (p["u_max"] * math.sqrt(p["dp_rated"]))
        else:
            raise ConfigError(src, "plant.params.k_u", "give k_u or q_rated (valve flow gain)")
        if p["P_r"] >= p["P_s"]:
            raise ConfigError(src, "plant.params.P_r", f"must be below P_s ({p['P_s']:g} Pa)")
        self.xmax = 0.5 * p["stroke"]
        self.Vmin = p["V0"] - p["A"] * self.xmax
        if not self.Vmin > 0:
            raise ConfigError(
                src,
                "plant.params.V0",
                f"must exceed A·stroke/2 = {p['A'] * self.xmax:g} m³ (dead volume > 0)",
            )
        self.prel = p["p_relief"] or 1.1 * p["P_s"]
        if self.prel <= p["P_s"]:
            raise ConfigError(src, "plant.params.p_relief", "must be above P_s")
        self.sq_lam = math.sqrt(p["dp_lam"])
        self.u = 0.0
        self.Ps = p["P_s"]

    def fastest_rate(self):
        p = self.p
        A = p["A"]
        return math.sqrt(p["beta_e"] * A * A * (1.0 / self.Vmin + 1.0 / p["V0"]) / p["m"])

    def _set_initial(self, init):
        p = self.p
        mid = 0.5 * (p["P_s"] + p["P_r"])
        self.x = init["position"]
        if abs(self.x) > self.xmax:
            raise ConfigError(self.source, "plant.initial.position", f"outside ±stroke/2 = ±{self.xmax:g} m")
        self.v = init["velocity"]
        self.P1 = init["p_a"] or mid
        self.P2 = init["p_b"] or mid

    def _set_inputs(self, c):
        um = self.p["u_max"]
        u = c.get("valve", self.u)
        self.u = um if u > um else (-um if u < -um else u)

    def _advance(self, n, h, sf):
        p = self.p
        A, V0, beta, Ct = p["A"], p["V0"], p["beta_e"], p["C_t"]
        m, b, Fc, vs = p["m"], p["b"], p["F_c"], p["v_s"]
        Pr, pmin, prel = p["P_r"], p["p_min"], self.prel
        Ps = p["P_s"] * sf
        self.Ps = Ps
        xmax = self.xmax
        dl, sq = p["dp_lam"], self.sq_lam
        g = self.ku * self.u
        x, v, P1, P2 = self.x, self.v, self.P1, self.P2
        fl = self.load_now
        tanh = math.tanh
        ss = _ssqrt
        for _ in range(n):
            Pl = P1 - P2
            # eq. 8-9: flows through the two metering lands
            if g >= 0.0:
                r1, d1 = ss(Ps - P1, dl, sq)
                r2, d2 = ss(P2 - Pr, dl, sq)
                q1, dq1 = g * r1, -g * d1  # dQ1/dP1 <= 0
                q2, dq2 = g * r2, g * d2  # dQ2/dP2 >= 0
            else:
                r1, d1 = ss(P1 - Pr, dl, sq)
                r2, d2 = ss(Ps - P2, dl, sq)
                q1, dq1 = g * r1, g * d1
                q2, dq2 = g * r2, -g * d2
            # eq. 7: linearly implicit in each chamber's own pressure
            k1 = beta / (V0 + A * x)
            k2 = beta / (V0 - A * x)
            f1 = k1 * (-A * v - Ct * Pl + q1)
            f2 = k2 * (A * v + Ct * Pl - q2)
            P1 += h * f1 / (1.0 + h * k1 * (Ct - dq1))
            P2 += h * f2 / (1.0 + h * k2 * (Ct + dq2))
            if P1 < pmin:
                P1 = pmin
            elif P1 > prel:
                P1 = prel
            if P2 < pmin:
                P2 = pmin
            elif P2 > prel:
                P2 = prel
            # eq. 10 with the new pressures, implicit in friction
            s = tanh(v / vs)
            f = (A * (P1 - P2) - b * v - Fc * s - fl) / m
            v += h * f / (1.0 + h * (b + Fc * (1.0 - s * s) / vs) / m)
            x += h * v
            if x > xmax:
                x = xmax
                if v > 0.0:
                    v = 0.0
            elif x < -xmax:
                x = -xmax
                if v < 0.0:
                    v = 0.0
        self.x, self.v, self.P1, self.P2 = x, v, P1, P2

    def _values(self):
        return {
            "position": self.x,
            "velocity": self.v,
            "p_a": self.P1,
            "p_b": self.P2,
            "p_s": self.Ps,
            "p_l": self.P1 - self.P2,
        }
