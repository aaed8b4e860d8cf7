"""Series-wound universal motor through a gearbox to a rotary load (eqs. 1–2).

    (L_a + L_f) di/dt = V − (R_a + R_f) i − E,       E = ω φ_m           (eq. 1, 2)
    J_eq dω/dt = τ_m − b_eq ω − τ_fs S_f(ω) − τ_L/(η N),  τ_m = i φ_m    (eq. 1, 2)

The field winding is in series with the armature, so the flux follows the current and
saturates: φ_m = φ_sat·tanh(k_phi·|i| / φ_sat). With `field_rectified: true` (default)
the field sits in a diode bridge, as in reversible series drives: the field polarity is
fixed, the armature current reverses, and τ_m = i·φ_m changes sign with V. With
`field_rectified: false` field and armature reverse together and the torque i·φ(i) is
always positive whatever the sign of V: the textbook universal-motor property.

Everything is written on the motor side: J_eq = J_m + J_load/(η N²),
b_eq = b_m + b_load/(η N²); position/velocity outputs are load side (θ_m/N, ω/N).

Integrator: linearly implicit Euler on the current (its self-Jacobian
−(R + ω·dφ/di)/L reaches 10⁴ 1/s at speed: time constants ≈ 0.1 ms), then the speed
with the new torque, implicit in the viscous and smoothed-Coulomb terms, then the angle
(symplectic order). The remaining explicit coupling is the electromechanical mode
ω_em = φ/√(L·J_eq), a few hundred rad/s, checked against the step.
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.emulation.plants.physical import PhysicalPlant

P = ParamSpec


class UniversalMotor(PhysicalPlant):
    model = "universal_motor"
    SUMMARY = "series-wound universal motor, gearbox, rotary load (eqs. 1-2)"
    LOAD_UNIT = "N·m at the load shaft"
    inputs = ("voltage",)
    outputs = ("position", "velocity", "current", "torque", "motor_velocity")
    DEFAULT_STEP = 2.5e-4
    PARAMS = (
        P("R_a", "Ω", "armature resistance"),
        P("R_f", "Ω", "series field resistance"),
        P("L_a", "H", "armature inductance"),
        P("L_f", "H", "series field inductance"),
        P("k_phi", "Wb/A", "unsaturated flux per ampere of field current (φ_m = k_phi·i)"),
        P("phi_sat", "Wb", "saturation flux (φ_m → phi_sat at large current)"),
        P("field_rectified", "-", "field in a diode bridge: torque reverses with the voltage", True, "bool"),
        P("J_m", "kg·m²", "motor rotor inertia"),
        P("b_m", "N·m·s/rad", "motor viscous friction", 0.0, "nonneg"),
        P("tau_fs", "N·m", "motor Coulomb friction torque τ_fs", 0.0, "nonneg"),
        P("omega_s", "rad/s", "Coulomb smoothing speed (S_f = tanh(ω/omega_s))", 1.0),
        P("gear_ratio", "-", "gear ratio N = ω_motor/ω_load", 1.0),
        P("efficiency", "-", "gear efficiency η (applied to the reflected load)", 1.0, "frac"),
        P("J_load", "kg·m²", "load inertia at the load shaft", 0.0, "nonneg"),
        P("b_load", "N·m·s/rad", "load viscous friction at the load shaft", 0.0, "nonneg"),
        P("V_max", "V", "drive voltage limit: |V| is clipped to this"),
    )
    INITIAL = (
        P("position", "rad", "load angle", 0.0, "any"),
        P("velocity", "rad/s", "load speed", 0.0, "any"),
        P("current", "A", "armature current", 0.0, "any"),
    )

    def _setup(self):
        p = self.p
        N, eta = p["gear_ratio"], p["efficiency"]
        self.R = p["R_a"] + p["R_f"]
        self.L = p["L_a"] + p["L_f"]
        self.J = p["J_m"] + p["J_load"] / (eta * N * N)
        self.b = p["b_m"] + p["b_load"] / (eta * N * N)
        self.N = N
        self.kload = 1.0 / (eta * N)
        self.V = 0.0

    def fastest_rate(self):
        # electromechanical mode at full (saturated) flux
        return self.p["phi_sat"] / math.sqrt(self.L * self.J)

    def _set_initial(self, init):
        self.i = init["current"]
        self.w = init["velocity"] * self.N
        self.th = init["position"] * self.N

    def _set_inputs(self, c):
        vmax = self.p["V_max"]
        v = c.get("voltage", self.V)
        self.V = vmax if v > vmax else (-vmax if v < -vmax else v)

    def flux(self, i: float) -> tuple[float, float]:
        """φ_m(i) and dφ_m/di (saturating, series field)."""
        ps, k = self.p["phi_sat"], self.p["k_phi"]
        if self.p["field_rectified"]:
            th = math.tanh(k * abs(i) / ps)
            return ps * th, k * (1.0 - th * th) * (1.0 if i >= 0 else -1.0)
        th = math.tanh(k * i / ps)
        return ps * th, k * (1.0 - th * th)

    def _advance(self, n, h, sf):
        R, L, J, b, kl = self.R, self.L, self.J, self.b, self.kload
        ps, k = self.p["phi_sat"], self.p["k_phi"]
        rect = self.p["field_rectified"]
        tfs, ws = self.p["tau_fs"], self.p["omega_s"]
        V = self.V * sf
        i, w, th = self.i, self.w, self.th
        fl = self.load_now
        tanh = math.tanh
        for _ in range(n):
            if rect:
                a = tanh(k * (i if i >= 0 else -i) / ps)
                phi = ps * a
                dphi = k * (1.0 - a * a) * (1.0 if i >= 0 else -1.0)
            else:
                a = tanh(k * i / ps)
                phi = ps * a
                dphi = k * (1.0 - a * a)
            # eq. 1, electrical: linearly implicit in i (only the damping part of ∂E/∂i)
            f = (V - R * i - w * phi) / L
            de = w * dphi
            jac = (R + (de if de > 0.0 else 0.0)) / L
            i += h * f / (1.0 + h * jac)
            if rect:
                a = tanh(k * (i if i >= 0 else -i) / ps)
            else:
                a = tanh(k * i / ps)
            tau = i * ps * a  # eq. 2, τ_m = i φ_m
            # eq. 1, mechanical: implicit in viscous + smoothed Coulomb friction
            s = tanh(w / ws)
            f = (tau - b * w - tfs * s - kl * fl) / J
            jac = (b + tfs * (1.0 - s * s) / ws) / J
            w += h * f / (1.0 + h * jac)
            th += h * w
        self.i, self.w, self.th = i, w, th
        self.tau = tau

    def _values(self):
        phi, _ = self.flux(self.i)
        N = self.N
        return {
            "position": self.th / N,
            "velocity": self.w / N,
            "current": self.i,
            "torque": self.i * phi,
            "motor_velocity": self.w,
        }
