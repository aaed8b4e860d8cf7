# Experiment 1's actuator in cascade form: the preset's salient PMSM (L_d = 0.37 mH,
# L_q = 1.2 mH) through a 5:1 gear and a 10 mm ball screw against 73 kN, the drive closing
# its own PI current loops (a CiA 402 drive in cyclic synchronous torque mode). GRC runs
# layers 1 and 2 with the paper's gains (k = 35, ε = 1, γ = 0.001, δ = 0.01) at 1 kHz and
# writes Sat(u1) as the drive's i_q set-point; the drive holds i_d = 0 itself. The emulator
# models that drive: PI loops designed from its motor data (800 Hz bandwidth) updated at
# 16 kHz, its integration sub-step (plant section).
#
# Scaling. `grc-hil advise profiles/pmsm_linear_eda_cst.yaml` (block below) chose x1 and x2
# in units of 0.1 mm: the velocity layer at ½k·α·s ≈ 400 1/s, 23× the position layer's
# 17.5 1/s and well under the drive's current loop (5000 1/s). With the sensor noise ×3 of
# the robustness harness that velocity gain carried the noise to the set-point and the
# layer limit-cycled (RMS 35× nominal); these units are twice as coarse (0.2 mm, velocity
# layer ≈ 200 1/s): nominal RMS 0.06 mm instead of 0.03 mm, and the noise case holds.
# Scales chosen by `grc-hil advise profiles/pmsm_linear_eda_cst.yaml` from step tests (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 0.002269 m/s/s per A from u1, decay 3.94 1/s, delay 1 samples, fit R² 0.976
# bandwidths ½k·α in the chosen units [1/s]: x1 17.5, x2 397
# margins: spacing ratios 23 (≥ 3); innermost g·dt 0.397 of its limit 1; closed-loop radius 0.9820
#   x2 stays stable with its α × [0.1, 2.5]
# rate_ok: True
name: pmsm_linear_eda_cst
description: PMSM linear EDA, 73 kN, the drive closing its current loops (cascade form)
kind: pmsm_linear
closed_by_device: x3          # the drive closes i_q and i_d; GRC's u1 is its i_q set-point
motion: linear
rate_hz: 1000

signals:                      # as the drive reports them (SI); max age before FAULT
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
states:                       # x_j = scale · (signal − offset)
  x1: {name: x_L, unit: 0.2 mm, signal: position, scale: 5000.0}
  x2: {name: xdot_L, unit: 0.2 mm/s, signal: velocity, scale: 5000.0}
controls:                     # u0 in x2's unit; u1 the drive's current set-point in A
  u0: {unit: 0.2 mm/s, u_min: -400.0, u_max: 400.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±8 cm/s
  u1: {unit: A, u_min: -400.0, u_max: 400.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: i_q_ref, safe: 0.0}
reference:                    # Jazar ch. 13 quintic, rest to rest: 0 → 10 cm in 4 s (in 0.2 mm)
  kind: quintic
  q0: 0.0
  q1: 500.0
  duration: 4.0
  t0: 0.5
  error_state: x1
plant:                        # emulator only: the controller never reads this section
  preset: pmsm_linear_eda     # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
  step_s: 6.25e-5             # 16 kHz: the drive's current loop runs every sub-step
  params: {current_loop: true, current_bandwidth_hz: 800.0}
