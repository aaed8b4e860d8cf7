# PMSM rotary EDA: a 4-pole-pair PMSM through a 10:1 gearbox swinging an arm against
# 100 N·m ± 20 N·m (gravity-like). The preset keeps the salient motor (L_d 0.52 mH,
# L_q 1.26 mH). GRC at 1 kHz with the paper's EDA gains (k = 35, ε = 1, γ = 0.001,
# δ = 0.01 in every subsystem); quintic 0 → 3 rad in 1.5 s (peak 3.75 rad/s).
#
# Scaling. GRC drops the derivative of each virtual control, so an inner layer must be
# faster than the one it serves (tests/test_grc.py); with one k the state units set the
# layer bandwidths ½k·α_j. Without an integrator the current layers are proportional:
# u_q = ½k·s3·(i_q,d − i_q) must also push against the back-EMF (ω_e ψ ≈ 17 V at
# 4 rad/s of the arm). In 33.3 A units (scale 0.03) the q current lagged its demand
# by ~30 A at that speed and the arm fell 1.3 rad behind a 6 rad move; 16.7 A units
# (scale 0.06) give ½k·s3/L_q ≈ 830 1/s (dt·g = 0.83, ZOH limit 2; 1.04 at −20 % L_q).
# The d axis: ½k·s4/L_d with s4 = 0.03 (33.3 A) ≈ 1000 1/s; s4 = 0.06 (dt·g = 2.0) diverged.
# Position and velocity in rad and rad/s (scale 1): the load offset shrinks with the
# position unit, and the velocity layer is still slower than the q-current layer because
# that layer reaches only part of its demand against R_s and the back-EMF.
#
# i_d with the salient preset (measured, `grc-hil sim`): the n_p·ω·L_q·i_q coupling on
# the d axis is answered by a proportional u_d only, so i_d is not held at 0 while the
# arm moves: |i_d| up to 5.4 A (rms 2.3 A) on this move, up to 12 A (rms 5.1 A) on
# 6 rad in 1.5 s (peak 7.5 rad/s); at rest rms 0.12 A (sensor noise). The
# (L_d − L_q)·i_d/ψ torque error this causes is 0.7 % per ampere of i_d (≈ 4 % here,
# ≈ 8 % on the fast move) and is taken up by the outer layers: position rms 6.4 mrad
# on the fast move.
name: pmsm_rotary_eda
description: PMSM rotary EDA, 10:1 gearbox, 100 N·m swing-arm load (salient motor)
kind: pmsm_rotary
motion: rotary
rate_hz: 1000
signals:                     # as the drive reports them (SI, load side); max age before FAULT
  position: {unit: rad, max_age_ms: 5}
  velocity: {unit: rad/s, max_age_ms: 5}
  i_a: {unit: A, max_age_ms: 5}
  i_b: {unit: A, max_age_ms: 5}
  theta_e: {unit: rad, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: theta, unit: rad, signal: position, scale: 1.0}
  x2: {name: omega, unit: rad/s, signal: velocity, scale: 1.0}
  x3: {name: i_q, unit: 16.7 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.06}
  x4: {name: i_d, unit: 33.3 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.03}
controls:                    # u_v limits in the unit shown; real inputs in volts
  u0: {unit: rad/s, u_min: -20.0, u_max: 20.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # arm speed
  u1: {unit: 16.7 A, u_min: -3.6, u_max: 3.6, k: 35, eps: 1, gamma: 0.001, delta: 0.01}    # ±60 A
  u2: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_q, safe: 0.0}      # |u_dq| ≤ u_dc/√3 = 173 V
  u3: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_d, safe: 0.0}
reference:                   # quintic rest to rest at the arm
  kind: quintic
  q0: 0.0
  q1: 3.0
  duration: 1.5
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_rotary_eda    # grc_hil/plants/presets/pmsm_rotary_eda.yaml, sources inside
