# Universal (series-wound) motor EDA: a 60 V motor turning a rotary load arm through a
# 10:1 gearbox against 50 N·m ± 10 N·m. GRC at 1 kHz with the paper's EDA gains
# (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every subsystem); quintic 0 → 1.5 rad in 2 s.
#
# Scaling. GRC drops the derivative of each virtual control, so an inner layer must be
# faster than the one it serves (tests/test_grc.py); with one k the state units set the
# layer bandwidths ½k·α_j. The armature current responds at di/dt ≈ 1/L = 1.3e4 A/s per
# V, so the current state is in units of 500 A (scale 0.002): current layer ≈ 440 1/s,
# under the 1 kHz sampling limit. Near the 50 N·m operating point (≈ 49 A) the motor gives
# ≈ 0.6 rad/s² per A at the load shaft. Without an integrator GRC holds the load with a
# steady offset that is fixed in state units (z1 ≈ 6.4e-4 here: the held current and the
# R·i voltage divided by (½k)²·½k), so the offset in radians shrinks as the position
# and velocity units shrink: 5 rad and 5 rad/s (scale 0.2) give 3.2 mrad. Measured: 0.02
# gives 32 mrad, 0.4 is still stable, from 0.8 on the velocity noise (0.01 rad/s) drives
# the voltage hard and the error grows again.
name: universal_motor_eda
description: series-wound universal motor EDA, 10:1 gearbox, 50 N·m rotary load
kind: universal_motor
motion: rotary
rate_hz: 1000
signals:                     # as the drive reports them (SI, load side); max age before FAULT
  position: {unit: rad, max_age_ms: 5}
  velocity: {unit: rad/s, max_age_ms: 5}
  current: {unit: A, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: theta, unit: 5 rad, signal: position, scale: 0.2}
  x2: {name: omega, unit: 5 rad/s, signal: velocity, scale: 0.2}
  x3: {name: i, unit: 500 A, signal: current, scale: 0.002}
controls:                    # u_v limits in the unit shown; the real input in volts
  u0: {unit: 5 rad/s, u_min: -6.0, u_max: 6.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±30 rad/s
  u1: {unit: 500 A, u_min: -0.3, u_max: 0.3, k: 35, eps: 1, gamma: 0.001, delta: 0.01}      # ±150 A
  u2: {unit: V, u_min: -60.0, u_max: 60.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: voltage, safe: 0.0}
reference:                   # quintic rest to rest at the load shaft, in the x1 unit (5 rad)
  kind: quintic
  q0: 0.0
  q1: 0.3                    # 1.5 rad
  duration: 2.0
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: universal_motor_eda   # grc_hil/plants/presets/universal_motor_eda.yaml, sources inside
