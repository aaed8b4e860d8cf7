# Pneumatic cylinder (32/12 mm bore/rod, 7 bar abs. supply, 2 kg payload, 20 N load),
# proportional valve with first-order spool dynamics (Table 1, PDA with valve dynamics: GRC
# runs position, velocity, acceleration and the spool layer and writes the valve voltage);
# GRC at 1 kHz, quintic 0 → 10 cm in 2 s. Gains: k = 3, ε = 1, γ = 0.001, δ = 0.01 in the
# velocity, acceleration and spool layers (the paper gives no PDA gains; its HDA set is
# used); the position layer adapts faster (γ0 = 1e4, δ0 = 1e-4, as pda_cylinder; below).
# This is not one of the paper's experiments: the rate, the units and γ0 are this
# profile's own; eqs. 20-22 and the paper's k, ε are used as written.
#
# Scaling. x1, x2, x3 keep the units pda_cylinder had (dm, dm/s, 100 m/s²: the acceleration
# layer is a weak damping term and the valve command is in effect proportional to the
# velocity and position errors; `grc-hil advise` fits x2 and x3 poorly, R² 0.77 and 0.55,
# because below the ≈ 10 Hz pneumatic natural frequency the valve sets the velocity).
# The spool layer x4 is the one the advisor measures well (R² 0.99: α = 0.064 m/s per V,
# decay λ = 322 1/s, the τ_v = 3 ms lag of eq. 11, delay 0 samples): its advised unit,
# 1/8300 m (0.12 mm), puts g·dt = ½k·α·s4·dt at 0.80, its discrete limit 2.02 (with λ)
# / 2.5, and u2's limit is the full travel ±1 mm in that unit (±8.3).
# Why the earlier units (x4 in mm, u2 ±1) limit-cycled u2 on every plant, nominal
# included (86 limit-to-limit switches, u2 at a limit 29 % of cycles): the spool layer
# had g = 96 1/s, g·dt 0.096, far *under* its sampling limit, but below the valve's own
# decay λ = 322 1/s, so the spool reached only g/(g + λ) = 23 % of u2 (0.23 mm of 1 mm)
# behind a 2.4 ms lag (pole λ + g = 418 rad/s). The velocity layer, at g·dt 1.3 in these
# units, relies on the acceleration term's phase lead around the pneumatic mode; that
# lag took it, the loop oscillated at ≈ 33 Hz and u2, the spool set-point, sat on its
# limits. Checks: with τ_v = 0.1 ms the same units do not limit-cycle; with u2 widened
# to ±4.3 mm (what brings the spool to full travel at 23 %) the loop limit-cycles
# through u1 and the valve instead; without Coulomb friction it is worse (not
# stick-slip); γ0 = 1e4 alone leaves it (88 switches). The advisor's linearised loop
# says so too (radius 1.007). With x4 at the advised unit the spool follows u2 at
# g/(g + λ) = 71 %, lagging 0.9 ms: no limit-cycle on any plant.
# Not taken: the advisor's x1..x3 (0.05 m, 0.05 m/s, 1.43 m/s²: acceleration layer
# ½k·α = 177 1/s). The reference ends at the stroke end, where chamber 2 is down to its
# dead volume: 5 mm from it the acceleration's gain per spool is 5.6× the mid-stroke
# one the step tests measure, and with those units the valve limit-cycles there (118
# switches), although the linearised margin holds to α × 10 (a reference ending 5 mm
# short passes the nominal plant).
# Position layer: with the paper's γ0 = 0.001 (time constant 1/(γδ) = 1e5 s) 2× the
# bore gave RMS 3.7× nominal (the valve's speed per volt sets the error, as in
# pda_cylinder); γ0 = 1e4, δ0 = 1e-4 give a time constant of 1 s and an equilibrium
# χ̂0 = ε z1²/(2 δ0).
# Rate: 1 kHz. At 500 Hz the same units track as at 1 kHz (nominal RMS 2.5 mm; 4 seeded
# plants and bore ×2 within the verdict; spool layer g·dt 1.6 of its limit 2.07), but the
# harness does not run its half-rate case: the advisor's linearised layers refuse 500 Hz
# with these units (radius 1.003; at 1 kHz too their chain of integrators has a slowly
# growing mode, radius 1.0014, that the pneumatic plant does not). At 250 Hz the spool layer's g·dt is 3.2, over its limit 2.27, and
# the valve limit-cycles (563 switches).
# Measured (`grc-hil sim pda_cylinder_valve --json`): nominal RMS 2.5 mm, max 4.8 mm, no
# control at a limit. Robustness harness (32 plants, search, variations): every case
# passes; worst plant RMS 1.5× nominal, adversarial 1.9×, bore ×2 2.0× (max 2.1×),
# noise ×3 1.0×.
# The valve is a 0–10 V proportional valve with its spool centred at 5 V: `neutral: 5.0`
# centres GRC's u on it (the command written is 5 V + u).
# `grc-hil advise`'s closed-loop check (README "Scaling advisor") sees the step tests' x1..x3
# limit-cycle the valve and comes to x1, x2 in 5 cm and x3 0.05, which pass the whole harness
# with half this profile's error (`python tools/advise_audit.py pda_cylinder_valve --plants
# 32 --search`: nominal / worst RMS 1.25 / 2.46 mm against 2.48 / 4.92 mm); the profile
# keeps these units, in which its figures, the README's and results.md's are given.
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
  x4: {name: W_x_v, unit: 0.12 mm spool, signal: spool, scale: 8300.0}
controls:
  u0: {unit: dm/s, u_min: -5.0, u_max: 5.0, k: 3, eps: 1, gamma: 1.0e+4, delta: 1.0e-4}
  u1: {unit: 100 m/s², u_min: -2.0, u_max: 2.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: 0.12 mm spool, u_min: -8.3, u_max: 8.3, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u3: {unit: V, u_min: 0.0, u_max: 10.0, neutral: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
    command: valve, safe: 5.0}
reference: {kind: quintic, q0: 0.0, q1: 1.0, duration: 2.0, t0: 0.5, error_state: x1}
plant:                       # emulator only: the controller never reads this section
  preset: pda_cylinder_valve   # grc_hil/plants/presets/pda_cylinder_valve.yaml, sources inside
