# Universal (series-wound) motor EDA: a 60 V motor turning a rotary load arm through a
# 10:1 gearbox against 50 N·m ± 10 N·m. GRC at 1 kHz with the paper's EDA gains
# (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every subsystem); quintic 0 → 1.5 rad in 2 s.
#
# Scaling (`grc-hil advise`, README "Scaling advisor"). With one k the state units set the
# layer bandwidths ½k·α_j. The hand-set units this profile had before (5 rad, 500 A) put
# the velocity layer at ≈ 1700 1/s, above the current layer (≈ 430 1/s): nominal RMS
# 0.7 mrad, but a motor with its torque constant 30 % low lost tracking (RMS 375× nominal,
# the current command pinned at its limit; the robustness harness, results.md). The advised
# units keep the current layer at 0.8 per sample, the velocity layer 3.3× slower and the
# position layer 14× slower again; every case of the harness passes. The price is the
# steady offset under the 50 N·m load, fixed in state units: RMS 0.012 rad instead of
# 0.0034 rad nominal (0.023 rad with the 25 rad units it shipped with before;
# `tools/advise_audit.py` compares the two on the harness's plants).
# advise's closed-loop check (block below) then halves the position unit, 12.5 → 6.25 rad:
# the velocity layer 1.7× below the current layer, every probe passes (x1 in 3.125 rad
# would put the velocity layer above the current layer serving it), and the whole harness
# passes (32 plants and the search; adversarial RMS 1.6× nominal): nominal RMS 0.0058 rad, worst 0.0094 rad,
# against 0.0117 / 0.0188 rad in the 12.5 rad units (`python tools/advise_audit.py
# universal_motor_eda --plants 32 --search` before this change).
# Scales chosen by `grc-hil advise universal_motor_eda --out profiles/universal_motor_eda.yaml` from step tests and closed-loop trials (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 theta: α = 1 rad/s per rad/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 omega: α = 0.6056 rad/s/s per A from x3, decay 29.2 1/s, delay 0 samples, fit R² 0.996
#   x3 i: α = 1.309e+04 A/s per V from u2, decay 384 1/s, delay 0 samples, fit R² 0.997
# bandwidths ½k·α in the chosen units [1/s]: x1 17.5, x2 484, x3 802
# margins: spacing ratios 28, 1.7 (≥ 3); innermost g·dt 0.802 of its limit 2.02; closed-loop radius 0.9832
#   x2 stays stable with its α × [0.1, 6.6]
#   x3 stays stable with its α × [0.1, 2.5]
#   the spacing allows the position layer's k0 up to 323 (½k0 ≤ x2's bandwidth / 3)
#   g2 / (g0 + α/g1) = 45.7 (> 1 needed)
# closed-loop check (grc_hil/analysis/refine.py): GRC with this control section on a test
#   trajectory, quintic moves 0 → 60 % → 0.24 (the reference's far end) → 30 % of the stroke (x1 units) at 0.8, 0.6, 1 × the reference's peak speed 0.225, 0.3 s dwells;
#   each candidate also with +1 sample delay, gain ×2, sensor noise ×3, gain ×0.5, gain ×0.5 and +1 sample delay;
#   robustness.verdict against the candidate's own run; 14 runs (at most 80)
#   open-loop advice: x1 0.08, x2 0.08, x3 0.0035: passes every run, worst RMS 0.0142
#   tried x1 0.32, x2 0.32, x3 0.0035: not run: x3's layer (802 1/s) is slower than the x2 layer it serves (969 1/s)
#   tried x1 0.16, x2 0.16, x3 0.007: not probed: its own run cannot beat the current one
#   tried x1 0.16, x2 0.16, x3 0.0018: not run: x3's layer (412 1/s) is slower than the x2 layer it serves (942 1/s)
#   chosen: x1 0.16, x2 0.16, x3 0.0035: passes every run, worst RMS 0.00709
# rate_ok: True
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
  x1: {name: theta, unit: 6.25 rad, signal: position, scale: 0.16}
  x2: {name: omega, unit: 6.25 rad/s, signal: velocity, scale: 0.16}
  x3: {name: i, unit: 286 A, signal: current, scale: 0.0035}
controls:                    # u_v limits in the unit shown; the real input in volts
  u0: {unit: 6.25 rad/s, u_min: -4.8, u_max: 4.8, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±30 rad/s
  u1: {unit: 286 A, u_min: -0.525, u_max: 0.525, k: 35, eps: 1, gamma: 0.001, delta: 0.01}    # ±150 A
  u2: {unit: V, u_min: -60.0, u_max: 60.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: voltage, safe: 0.0}
reference:                   # quintic rest to rest at the load shaft, in the x1 unit (6.25 rad)
  kind: quintic
  q0: 0.0
  q1: 0.24                   # 1.5 rad
  duration: 2.0
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: universal_motor_eda   # grc_hil/plants/presets/universal_motor_eda.yaml, sources inside
