# Pneumatic cylinder (32/12 mm bore/rod, 7 bar abs. supply, 2 kg payload, 20 N load),
# proportional valve with first-order spool dynamics (Table 1, PDA with valve dynamics);
# GRC at 1 kHz with k = 3, ε = 1, γ = 0.001, δ = 0.01 in every subsystem (the paper gives
# no PDA gains; its HDA set is used), quintic 0 → 10 cm in 2 s.
#
# Scaling. x1, x2 share one scale (ẋ_d enters z2 in x1 units per second). Position in dm
# and acceleration in units of 100 m/s² keep the acceleration layer, which sees the
# accelerometer noise, from chattering the valve: measured with k = 3 over scales
# x1 ∈ {10, 100}, x3 ∈ {0.01, 0.001, 0.0001}, spool ∈ {100, 1000}, this set is the most accurate
# one that keeps the valve off its limits.
# The valve is a 0–10 V proportional valve with its spool centred at 5 V: `neutral: 5.0`
# centres GRC's u on it (the command written is 5 V + u).
name: pda_cylinder_valve
description: pneumatic cylinder, proportional valve with spool dynamics
kind: pda_valve
motion: linear
rate_hz: 1000
signals:
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  acceleration: {unit: m/s², max_age_ms: 5}
  spool: {unit: m, max_age_ms: 5}
states:
  x1: {name: x_L, unit: dm, signal: position, scale: 10.0}
  x2: {name: xdot_L, unit: dm/s, signal: velocity, scale: 10.0}
  x3: {name: xddot_L, unit: 100 m/s², signal: acceleration, scale: 0.01}
  x4: {name: W_x_v, unit: mm spool, signal: spool, scale: 1000.0}
controls:
  u0: {unit: dm/s, u_min: -5.0, u_max: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 100 m/s², u_min: -2.0, u_max: 2.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: mm spool, u_min: -1.0, u_max: 1.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u3: {unit: V, u_min: 0.0, u_max: 10.0, neutral: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
    command: valve, safe: 5.0}
reference: {kind: quintic, q0: 0.0, q1: 1.0, duration: 2.0, t0: 0.5, error_state: x1}
plant:                       # emulator only: the controller never reads this section
  preset: pda_cylinder_valve   # grc_hil/plants/presets/pda_cylinder_valve.yaml, sources inside
