# Pneumatic cylinder (32/12 mm bore/rod, 7 bar abs. supply, 2 kg payload, 20 N load),
# proportional valve without valve dynamics (Table 1, PDA without valve dynamics);
# GRC at 1 kHz, quintic 0 → 10 cm in 2 s. Gains: k = 3, ε = 1, γ = 0.001, δ = 0.01 in
# the velocity and acceleration layers (the paper gives no PDA gains; its HDA set is
# used); the position layer adapts faster (γ0 = 1e4, δ0 = 1e-4, this profile's own, see
# below).
#
# Scaling. x1, x2 share one scale (ẋ_d enters z2 in x1 units per second). Position in dm
# and acceleration in units of 100 m/s² keep the acceleration layer, which sees the
# accelerometer noise, from chattering the valve: measured with k = 3 over scales
# x1 ∈ {10, 100}, x3 ∈ {0.01, 0.001, 0.0001}, this set is the most accurate
# one that keeps the valve off its limits. These are not `grc-hil advise`'s units: its
# first-order fits of x2 and x3 explain their step responses poorly (R² 0.79, 0.61; it
# warns), because below the ≈ 10 Hz pneumatic natural frequency the air's compressibility
# makes the valve set the velocity, not the rate of the acceleration. Its units (0.5 m,
# 5 m/s²) track 4.7× worse with the same gains (RMS 7.9 mm against 1.7 mm) and fail the
# robustness harness as well (bore ×2: 3.1× nominal).
# With these units the acceleration layer is a weak damping term and the valve command is
# in effect proportional to the velocity and position errors, so the tracking error scales
# with 1 / (the valve's speed per volt): 2× the bore (4× the area) gave RMS 4.0× nominal
# with the paper's γ0, the valve at most 0.7 V from its neutral (of ±5 V): not a command
# limit, a loop gain. Eq. 22's adaptive gain is the law's answer; with the paper's
# γ = 0.001 it does nothing in a 3.5 s run (time constant 1/(γδ) = 1e5 s). γ0 = 1e4,
# δ0 = 1e-4 give the position layer a time constant of 1 s and an equilibrium
# χ̂0 = ε z1² / (2 δ0) that doubles its gain once the position error stays at 2.4 mm:
# nominal RMS 1.4 mm, bore ×2 2.4× nominal, and every case of the harness passes.
# The valve is a 0–10 V proportional valve with its spool centred at 5 V: `neutral: 5.0`
# centres GRC's u on it (the command written is 5 V + u).
name: pda_cylinder
description: pneumatic cylinder, proportional valve
kind: pda
motion: linear
rate_hz: 1000
signals:
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  acceleration: {unit: m/s², max_age_ms: 5}
states:
  x1: {name: x_L, unit: dm, signal: position, scale: 10.0}
  x2: {name: xdot_L, unit: dm/s, signal: velocity, scale: 10.0}
  x3: {name: xddot_L, unit: 100 m/s², signal: acceleration, scale: 0.01}
controls:
  u0: {unit: dm/s, u_min: -5.0, u_max: 5.0, k: 3, eps: 1, gamma: 1.0e+4, delta: 1.0e-4}
  u1: {unit: 100 m/s², u_min: -2.0, u_max: 2.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: V, u_min: 0.0, u_max: 10.0, neutral: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
    command: valve, safe: 5.0}
reference: {kind: quintic, q0: 0.0, q1: 1.0, duration: 2.0, t0: 0.5, error_state: x1}
plant:                       # emulator only: the controller never reads this section
  preset: pda_cylinder   # grc_hil/plants/presets/pda_cylinder.yaml, sources inside
