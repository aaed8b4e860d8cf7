# Experiment 1's actuator in cascade form: the preset's salient PMSM (L_d = 0.37 mH,
# L_q = 1.2 mH) through a 5:1 gear and a 10 mm ball screw against 73 kN, the drive closing
# its own current loops (a CiA 402 drive in cyclic synchronous torque mode). GRC runs
# layers 1 and 2 with the paper's gains (k = 35, ε = 1, γ = 0.001, δ = 0.01) at 1 kHz and
# writes Sat(u1) as the drive's i_q set-point; the drive holds i_d = 0 itself. The emulator
# models that drive: PI loops designed from its motor data (800 Hz bandwidth) updated at
# 16 kHz, its integration sub-step, with the speed voltages fed forward and the voltage
# given to u_d first at the inverter's limit (`current_decoupling: true`, as servo drives do).
#
# Scaling: the units `grc-hil advise profiles/pmsm_linear_eda_cst.yaml` chooses (its step
# tests and closed-loop check in the block below): x1, x2 in 0.1 mm, the velocity layer at
# ½k·α·s ≈ 390 1/s, 22× the position layer's 17.5 1/s, its g·dt 0.39 of the sampling
# limit; 0.05 mm units limit-cycle the set-point with three times the sensor noise. The
# i_q set-point is limited to the motor's nominal 240 A (PLANT_PARAMETERS.md: nominal
# 240 A, limit 400 A; 240 A give 202 kN, 2.8× the load). Nominal RMS 0.03 mm, max 0.04 mm;
# the robustness harness passes (32/32 plants, the worst the adversarial plant at RMS 2.2×
# nominal).
#
# A drive without the feed-forward (`current_decoupling: false`: two plain PI loops, the
# voltage vector scaled down at the limit) needs coarser units. At speed n_p ω L_q Δi_q
# pushes its i_d aside, and once the vector reaches u_dc/√3, i_d escapes and eq. 4's
# (L_d − L_q)·i_d cancels magnet flux: on the harness's adversarial plant (R_s, L_d, ψ,
# J_m × 0.7, L_q, b, F_c × 1.3, load × 1.5) a held set-point of 240 A reaches 0.050 m/s,
# 300 A 0.040 m/s and 400 A 0.029 m/s (the quintic peaks at 0.047 m/s; the decoupled drive
# reaches 0.062 m/s with any of them, i_d at 0: `tests/test_cascade.py`). There the 0.1 mm
# units fail that plant (RMS 5.1× nominal, i_q_ref at its limit 37 % of cycles) and 0.5 mm
# units pass it (2.5×) at five times the nominal error (RMS 0.15 mm).
# Scales chosen by `grc-hil advise profiles/pmsm_linear_eda_cst.yaml` from step tests and closed-loop trials (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 0.002235 m/s/s per A from u1, decay 2.43 1/s, delay 1 samples, fit R² 0.947
# bandwidths ½k·α in the chosen units [1/s]: x1 17.5, x2 391
# margins: spacing ratios 22 (≥ 3); innermost g·dt 0.391 of its limit 1; closed-loop radius 0.9819
#   x2 stays stable with its α × [0.1, 2.5]
#   the spacing allows the position layer's k0 up to 261 (½k0 ≤ x2's bandwidth / 3)
# closed-loop check (grc_hil/analysis/refine.py): GRC with this control section on a test
#   trajectory, quintic moves 0 → 60 % → 200 (the reference's far end) → 30 % of the stroke (x1 units) at 0.8, 0.6, 1 × the reference's peak speed 93.75, 0.3 s dwells;
#   each candidate also with gain ×2, sensor noise ×3, 16-bit, gain ×0.5, +1 sample delay, gain ×0.5 and +1 sample delay;
#   margin probes (reported and a tie-breaker, they do not decide): +1 sample delay, gain ×0.5 and +1 sample delay (the step tests saw 1 samples of latency, under the 4 from which one more sample is within the harness's ±30 %);
#   robustness.verdict against the candidate's own run; 10 runs (at most 80) and 2 on the profile's own reference (its first 5 s)
#   open-loop advice: x1 1e+04, x2 1e+04: passes every run, worst RMS 5.85e-05
#   tried x1 2e+04, x2 2e+04: sensor noise ×3, 16-bit: i_q_ref limit-cycles (38 limit-to-limit switches)
#   tried x1 4e+03, x2 4e+03: not probed: its own run cannot beat the current one
#   chosen: the open-loop advice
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
  x1: {name: x_L, unit: 0.1 mm, signal: position, scale: 10000.0}
  x2: {name: xdot_L, unit: 0.1 mm/s, signal: velocity, scale: 10000.0}
controls:                     # u0 in x2's unit; u1 the drive's current set-point in A
  u0: {unit: 0.1 mm/s, u_min: -800.0, u_max: 800.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±8 cm/s
  u1: {unit: A, u_min: -240.0, u_max: 240.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,   # the motor's nominal current
       command: i_q_ref, safe: 0.0}
reference:                    # Jazar ch. 13 quintic, rest to rest: 0 → 10 cm in 4 s (in 0.1 mm)
  kind: quintic
  q0: 0.0
  q1: 1000.0
  duration: 4.0
  t0: 0.5
  error_state: x1
plant:                        # emulator only: the controller never reads this section
  preset: pmsm_linear_eda     # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
  step_s: 6.25e-5             # 16 kHz: the drive's current loop runs every sub-step
  params: {current_loop: true, current_bandwidth_hz: 800.0, current_decoupling: true}
