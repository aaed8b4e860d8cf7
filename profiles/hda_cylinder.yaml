# Valve-controlled double-rod hydraulic cylinder (80/50 mm, 20 MPa) lifting 20 kN ± 5 kN,
# no valve dynamics (Table 1, HDA without valve). GRC at 1 kHz with the paper's HDA gains
# (k = 3, ε = 1, γ = 0.001, δ = 0.01 in every subsystem); quintic 0 → 10 cm in 2 s.
#
# Scaling. GRC drops the derivative of each virtual control, so an inner layer must be
# faster than the one it serves (tests/test_grc.py); x1 and x2 share one scale, since ẋ_d
# enters z2 in the x1 unit per second. With k = 3 the loop is proportional and weak:
# holding the load needs P_l ≈ 6.5 MPa, which GRC only gets from a standing position
# error fixed in state units (≈ x3 needed / ((½k)² + 1)). So P_l is in units of 4 MPa
# (scale 2.5e-7: x3 needed ≈ 1.6) and position/velocity in cm, cm/s (scale 100).
# Measured rms error (mm) over cm/cm with 1, 0.5, 0.25 (×1e-6) pressure scales: 19.7,
# 10.8, 6.8; cm scale 2 → worse (valve chatter), 10 → 20 mm.
# Weakness: with the paper's k = 3 the tracking error stays at several mm under this load
# and the valve command is noisy (the 25 kPa pressure-sensor noise is amplified); a
# larger k in the outer layers would help but is not the paper's tuning.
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
  x1: {name: x_L, unit: cm, signal: position, scale: 100.0}
  x2: {name: xdot_L, unit: cm/s, signal: velocity, scale: 100.0}
  x3: {name: P_l, unit: 4 MPa, signal: {difference: [p_a, p_b]}, scale: 2.5e-7}
controls:                    # u_v limits in the unit shown; the valve in volts
  u0: {unit: cm/s, u_min: -30.0, u_max: 30.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}     # ±0.3 m/s
  u1: {unit: 4 MPa, u_min: -4.5, u_max: 4.5, k: 3, eps: 1, gamma: 0.001, delta: 0.01}      # ±18 MPa
  u2: {unit: V, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
       command: valve, safe: 0.0}    # servo valve ±10 V, 0 V = centred
reference:                   # quintic rest to rest, in cm
  kind: quintic
  q0: 0.0
  q1: 10.0
  duration: 2.0
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: hda_cylinder       # grc_hil/plants/presets/hda_cylinder.yaml, sources inside
