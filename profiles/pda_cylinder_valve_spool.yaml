# PDA with valve dynamics in cascade form: the cylinder and valve of pda_cylinder_valve.yaml
# (32/12 mm bore/rod, 7 bar abs. supply, 2 kg payload, 20 N load, ±1 mm spool), the valve
# closing its own spool position loop with its onboard electronics (a closed-loop
# proportional valve, Festo MPYE class: the 0-10 V command is the spool set-point, 5 V
# centred). GRC runs layers 1-3 (position, velocity, acceleration) at 1 kHz and writes
# Sat(u2), the x4 = W·x_v reference, as the valve's set-point; quintic 0 → 10 cm in 2 s.
# Gains: k = 3, ε = 1, γ = 0.001, δ = 0.01 in the velocity and acceleration layers (the paper
# gives no PDA gains; its HDA set is used); the position layer adapts faster (γ0 = 1e4,
# δ0 = 1e-4, as pda_cylinder; see below).
# The emulator models the valve electronics (plant section; assumed data of the class, no
# datasheet): 100 Hz −3 dB spool bandwidth (ζ = 0.707) updated at 10 kHz, its sub-step, a
# 10 g spool driven with at most 5 N; the stops 10 % beyond full opening
# (grc_hil/emulation/plants/spool.py).
#
# Scaling. `grc-hil advise pda_cylinder_valve_spool` (block below) chose x1, x2 in 0.2 m:
# kept. For x3 it chose 4.76 m/s² units (acceleration layer ½k·α ≈ 111 1/s); with those
# the valve limit-cycles between 0 and 10 V (415 switches in 3 s) on the nominal plant:
# the accelerometer path's 5-sample delay and the spool's lag leave the linearised margin
# the advisor computes, not the real one (it warns that its x3 fit is poor, R² 0.61). Measured with `grc-hil sim` and 4 harness plants
# over x3 ∈ {0.21, 0.1, 0.05, 0.02, 0.01} (x1, x2 at 5), and x1, x2 ∈ {4, 5, 6, 7, 8, 10, 20}:
# at x3 0.1 the valve limit-cycles on one plant in four, from x1 = 6 up on the adversarial
# plant, from x1 = 10 up on most plants (u1 or the valve switching between their limits);
# x3 in 50 m/s² (0.02) is five times off the first limit-cycle. (These scans ran with the
# paper's γ0.)
# Position layer. With these units the valve command is in effect proportional to the
# velocity and position errors, so with the paper's γ0 = 0.001 (eq. 22's time constant
# 1/(γδ) = 1e5 s) the error scaled with 1 / (the valve's speed per volt): 2× the bore gave
# RMS 3.8× nominal, the adversarial plant (bore × 1.3, C_d and area_max × 0.7) 3.3×.
# γ0 = 1e4, δ0 = 1e-4 give it a time constant of 1 s and an equilibrium χ̂0 = ε z1²/(2 δ0)
# that doubles its gain once the error stays at 4.9 mm; twice that rate (2e4, 5e-5) and
# more make the 2×-bore valve limit-cycle (144 switches).
# Measured (`grc-hil sim pda_cylinder_valve_spool --json`): nominal RMS 2.8 mm, max 5.2 mm
# (pda_cylinder_valve, GRC closing the spool layer itself: RMS 2.9 mm, max 6.3 mm, but its
# u2 at a limit 29 % of cycles and limit-cycling on every harness plant). Robustness harness
# (32 plants, search, variations): every case passes; worst plant RMS 1.75× nominal,
# adversarial 2.2×, bore ×2 2.4× (the valve never at a limit), noise ×3 1.0×, 500 Hz 1.0×.
# `grc-hil advise`'s closed-loop check (README "Scaling advisor") sees the step tests' x3
# limit-cycle the valve and comes back to the 0.02 here (`python tools/advise_audit.py
# pda_cylinder_valve_spool --plants 32 --search`: reproduced).
# Scales chosen by `grc-hil advise pda_cylinder_valve_spool` from step tests (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 0.8925 m/s/s per m/s² from x3, decay 0 1/s, delay 0 samples, fit R² 0.828
#   x3 xddot_L: α = 352.6 m/s²/s per V from u2, decay 0 1/s, delay 5 samples, fit R² 0.612
# bandwidths ½k·α in the advisor's units [1/s]: x1 1.5, x2 31.9, x3 111 (x3 here: 10.6)
# margins: spacing ratios 21, 3.5 (≥ 3); innermost g·dt 0.111 of its limit 0.285
# rate_ok: True
name: pda_cylinder_valve_spool
description: pneumatic cylinder, proportional valve closing its own spool loop (cascade form)
kind: pda_valve
closed_by_device: x4          # the valve's electronics close the spool; GRC's u2 is its set-point
motion: linear
rate_hz: 1000
signals:
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  acceleration: {unit: m/s², max_age_ms: 5}
states:
  x1: {name: x_L, unit: 0.2 m, signal: position, scale: 5.0}
  x2: {name: xdot_L, unit: 0.2 m/s, signal: velocity, scale: 5.0}
  x3: {name: xddot_L, unit: 50 m/s², signal: acceleration, scale: 0.02}
controls:
  u0: {unit: 0.2 m/s, u_min: -2.5, u_max: 2.5, k: 3, eps: 1, gamma: 1.0e+4, delta: 1.0e-4}
  u1: {unit: 50 m/s², u_min: -4.0, u_max: 4.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: V, u_min: 0.0, u_max: 10.0, neutral: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
    command: valve, safe: 5.0}
reference: {kind: quintic, q0: 0.0, q1: 0.5, duration: 2.0, t0: 0.5, error_state: x1}
plant:                       # emulator only: the controller never reads this section
  preset: pda_cylinder_valve   # grc_hil/plants/presets/pda_cylinder_valve.yaml, sources inside
  step_s: 1.0e-4               # 10 kHz: the valve electronics update every sub-step
  params: {spool_loop: true, spool_bandwidth_hz: 100.0, spool_damping: 0.7071,
           spool_mass: 0.01, spool_force_max: 5.0}
