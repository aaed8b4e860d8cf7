# Pneumatic cylinder (32/12 mm bore/rod, 7 bar abs. supply, 2 kg payload, 20 N load),
# proportional valve without valve dynamics (Table 1, PDA without valve dynamics);
# GRC at 1 kHz, quintic 0 → 10 cm in 2 s. Gains: k = 3, ε = 1, γ = 0.001, δ = 0.01 in
# the velocity and acceleration layers (the paper gives no PDA gains; its HDA set is
# used); the position layer adapts faster (γ0 = 1e4, δ0 = 1e-4, this profile's own, see
# below).
#
# Scaling. x1, x2 share one scale (ẋ_d enters z2 in x1 units per second). The hand-set
# units this profile had (position in dm, acceleration in 100 m/s²) kept the acceleration
# layer, which sees the accelerometer noise, from chattering the valve: measured with k = 3
# over x1 ∈ {10, 100}, x3 ∈ {0.01, 0.001, 0.0001}, the most accurate set that kept the
# valve off its limits. `grc-hil advise`'s step tests alone do not give usable units: their
# first-order fits of x2 and x3 explain the responses poorly (R² 0.79, 0.61; it warns),
# because below the ≈ 10 Hz pneumatic natural frequency the air's compressibility makes the
# valve set the velocity, not the rate of the acceleration, and their units (0.5 m, 5 m/s²)
# make the valve limit-cycle with one more sample of delay. Its closed-loop check (block
# below) steps from there to the units here, 0.05 m and 40 m/s² (x1 2×, x3 2.5× the
# hand-set scales): every probe passes, and so does the whole robustness harness (32
# plants and the search; worst case bore ×2, RMS 2.3× nominal): nominal RMS 0.75 mm, worst
# 1.7 mm, against 1.44 / 3.4 mm in dm and 100 m/s² (`python tools/advise_audit.py
# pda_cylinder --plants 32 --search` before this change). The limits are the same
# physical ones (u0 ±0.5 m/s, u1 ±200 m/s²). The figures below were measured in the dm
# units.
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
# Scales chosen by `grc-hil advise pda_cylinder --out profiles/pda_cylinder.yaml` from step tests and closed-loop trials (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 1.495 m/s/s per m/s² from x3, decay 0 1/s, delay 0 samples, fit R² 0.785
#   x3 xddot_L: α = 363.7 m/s²/s per V from u2, decay 0 1/s, delay 5 samples, fit R² 0.614
# bandwidths ½k·α in the chosen units [1/s]: x1 1.5, x2 1.79e+03, x3 13.6
# margins: spacing ratios 1.2e+03, 0.0076 (≥ 3); innermost g·dt 0.0136 of its limit 0.285; closed-loop radius 1.0471
#   x2 stays stable with its α × [1, 1]
#   x3 stays stable with its α × [1, 1]
#   the spacing allows the position layer's k0 up to 1.2e+03 (½k0 ≤ x2's bandwidth / 3)
#   g2 / (g0 + α/g1) = 6.3 (> 1 needed)
# warning: x2 (xdot_L): the first-order fit explains its step response poorly (R² 0.79 < 0.8); its gain and the scale built on it are unreliable
# warning: x3 (xddot_L): the first-order fit explains its step response poorly (R² 0.61 < 0.8); its gain and the scale built on it are unreliable
# warning: x3 (xddot_L): its step response leaves its noise 16 samples after the step, beyond the 5 samples of delay the margins model; at 16 samples its sampling limit is g·dt 0.0952, the advised g·dt is 0.0136
# closed-loop check (grc_hil/analysis/refine.py): GRC with this control section on a test
#   trajectory, quintic moves 0 → 60 % → 2 (the reference's far end) → 30 % of the stroke (x1 units) at 0.8, 0.6, 1 × the reference's peak speed 1.875, 0.3 s dwells;
#   each candidate also with +1 sample delay, gain ×2, sensor noise ×3, gain ×0.5, gain ×0.5 and +1 sample delay;
#   robustness.verdict against the candidate's own run; 46 runs (at most 80)
#   open-loop advice: x1 2, x2 2, x3 0.2: +1 sample delay: valve limit-cycles (575 limit-to-limit switches)
#   tried x1 4, x2 4, x3 0.2: +1 sample delay: valve limit-cycles (423 limit-to-limit switches)
#   tried x1 10, x2 10, x3 0.2: nominal: valve limit-cycles (139 limit-to-limit switches)
#   tried x1 4, x2 4, x3 0.4: nominal: valve limit-cycles (899 limit-to-limit switches)
#   tried x1 4, x2 4, x3 0.1: passes every run, worst RMS 0.00511
#   tried x1 4, x2 4, x3 0.05: passes every run, worst RMS 0.00508
#   tried x1 4, x2 4, x3 0.025: passes every run, worst RMS 0.00508
#   tried x1 10, x2 10, x3 0.025: passes every run, worst RMS 0.00214
#   tried x1 40, x2 40, x3 0.025: +1 sample delay: valve at a limit 32 % of cycles; +1 sample delay: valve limit-cycles (364 limit-to-limit switches) (+1 more)
#   tried x1 20, x2 20, x3 0.05: passes every run, worst RMS 0.0011
#   tried x1 20, x2 20, x3 0.013: +1 sample delay: valve limit-cycles (56 limit-to-limit switches); +1 sample delay: virtual u1 limit-cycles (12 limit-to-limit switches)
#   chosen: x1 20, x2 20, x3 0.025: passes every run, worst RMS 0.00129
# rate_ok: True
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
  x1: {name: x_L, unit: 0.05 m, signal: position, scale: 20.0}
  x2: {name: xdot_L, unit: 0.05 m/s, signal: velocity, scale: 20.0}
  x3: {name: xddot_L, unit: 40 m/s², signal: acceleration, scale: 0.025}
controls:
  u0: {unit: 0.05 m/s, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 1.0e+4, delta: 1.0e-4}
  u1: {unit: 40 m/s², u_min: -5.0, u_max: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: V, u_min: 0.0, u_max: 10.0, neutral: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
    command: valve, safe: 5.0}
reference: {kind: quintic, q0: 0.0, q1: 2.0, duration: 2.0, t0: 0.5, error_state: x1}   # 10 cm in 0.05 m
plant:                       # emulator only: the controller never reads this section
  preset: pda_cylinder   # grc_hil/plants/presets/pda_cylinder.yaml, sources inside
