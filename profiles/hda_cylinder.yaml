# Valve-controlled double-rod hydraulic cylinder (80/50 mm, 20 MPa) lifting 20 kN ± 5 kN,
# no valve dynamics (Table 1, HDA without valve). GRC at 1 kHz; quintic 0 → 10 cm in 2 s.
# Gains: the paper's HDA set (k = 3, ε = 1, γ = 0.001, δ = 0.01) in the velocity and
# pressure layers; the position layer's k0 = 100 is this profile's own (it is not one of
# the paper's experiments): see below.
#
# Scaling (`grc-hil advise`, README "Scaling advisor"). GRC drops the derivative of each
# virtual control, so an inner layer must be faster than the one it serves; x1 and x2 share
# one scale. The hand-set units this profile had before (cm, 4 MPa) put the velocity layer
# at ½k·α ≈ 4200 1/s (4.2 per sample), 26× *faster* than the pressure layer serving it
# (≈ 160 1/s): nominal RMS 6.8 mm, but velocity and load pressure rang at ≈ 100 Hz with u1
# at its ±18 MPa limits 11 % of the nominal run; on 4 of the 32 harness plants, on bore ×2
# and on the adversarial plant (A × 1.3, m × 0.7: a larger A/m speeds the velocity layer up
# further) u1 sat at its limits 28–68 % of the run and, in 4 of those 6 cases, limit-cycled
# between them (13–847 switches).
# The advised units put the pressure layer at 0.79 per sample and the velocity layer 4.5×
# slower. With k0 = 3 the position layer would then run at 1.5 1/s and the 20 kN load
# would leave a standing error ≈ (load acceleration) / (h0 · g1) ≈ 12 cm (RMS 11 cm on a
# 10 cm stroke); k0 = 100 puts it at 50 1/s, 3.5× below the velocity layer (the advisor's
# bound is k0 ≤ 117): RMS 5.7 mm, and every case of the robustness harness passes.
# u0's limit: holding the load takes a velocity offset ≈ (load acceleration) / g1 ≈
# 0.26 m/s, up to ≈ 0.55 m/s on the harness's worst plant (A × 0.7, load × 1.5); the old
# ±0.3 m/s, carried over unit for unit, pinned u0 at its limit on half the plants. The
# advisor keeps u0 able to ask for u1's whole ±18 MPa through the velocity layer
# (u0's limit ≥ u1's limit / h1 in the x2 unit: ±0.75 m/s), as the old units did.
# Scales chosen by `grc-hil advise hda_cylinder --out profiles/hda_cylinder.yaml` from step tests (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 7.016e-06 m/s/s per Pa from x3, decay 90.6 1/s, delay 0 samples, fit R² 0.987
#   x3 P_l: α = 4.363e+08 Pa/s per V from u2, decay 185 1/s, delay 0 samples, fit R² 0.981
# bandwidths ½k·α in the chosen units [1/s]: x1 50, x2 175, x3 785
# margins: spacing ratios 3.5, 4.5 (≥ 3); innermost g·dt 0.785 of its limit 2.01; closed-loop radius 0.9634
#   x2 stays stable with its α × [0.1, 10]
#   x3 stays stable with its α × [0.1, 2.5]
#   the spacing allows the position layer's k0 up to 117 (½k0 ≤ x2's bandwidth / 3)
#   g2 / (g0 + α/g1) = 15.5 (> 1 needed)
# rate_ok: True
name: hda_cylinder
description: valve-controlled double-rod hydraulic cylinder, 20 kN lifted load
kind: hda_cylinder
motion: linear
rate_hz: 1000
signals:                     # as the valve controller reports them (SI); max age before FAULT
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  p_a: {unit: Pa, max_age_ms: 5}
  p_b: {unit: Pa, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: x_L, unit: 0.05 m, signal: position, scale: 20.0}
  x2: {name: xdot_L, unit: 0.05 m/s, signal: velocity, scale: 20.0}
  x3: {name: P_l, unit: 8.33e+05 Pa, signal: {difference: [p_a, p_b]}, scale: 1.2e-6}
controls:                    # u_v limits in the unit shown; the valve in volts
  u0: {unit: 0.05 m/s, u_min: -15.0, u_max: 15.0, k: 100, eps: 1, gamma: 0.001, delta: 0.01}   # ±0.75 m/s
  u1: {unit: 8.33e+05 Pa, u_min: -21.6, u_max: 21.6, k: 3, eps: 1, gamma: 0.001, delta: 0.01}  # ±18 MPa
  u2: {unit: V, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
       command: valve, safe: 0.0}    # servo valve ±10 V, 0 V = centred
reference:                   # quintic rest to rest, in the x1 unit (5 cm)
  kind: quintic
  q0: 0.0
  q1: 2.0
  duration: 2.0
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: hda_cylinder       # grc_hil/plants/presets/hda_cylinder.yaml, sources inside
