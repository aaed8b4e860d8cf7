# Experiment 1's actuator in cascade form: the preset's salient PMSM (L_d = 0.37 mH,
# L_q = 1.2 mH) through a 5:1 gear and a 10 mm ball screw against 73 kN, the drive closing
# its own PI current loops (a CiA 402 drive in cyclic synchronous torque mode). GRC runs
# layers 1 and 2 with the paper's gains (k = 35, ε = 1, γ = 0.001, δ = 0.01) at 1 kHz and
# writes Sat(u1) as the drive's i_q set-point; the drive holds i_d = 0 itself. The emulator
# models that drive: PI loops designed from its motor data (800 Hz bandwidth) updated at
# 16 kHz, its integration sub-step (plant section).
#
# Scaling and the set-point limit. `grc-hil advise profiles/pmsm_linear_eda_cst.yaml`
# (its step tests in the block below) puts x1 and x2 in units of 0.1 mm: the velocity
# layer at ½k·α·s ≈ 400 1/s, its g·dt at the sampling limit / 2.5. These units are five
# times as coarse (0.5 mm, velocity layer ≈ 80 1/s, 4.5× the position layer's 17.5 1/s) and
# the i_q set-point is limited to the motor's nominal 240 A (PLANT_PARAMETERS.md: nominal
# 240 A, limit 400 A; 240 A give 202 kN, 2.8× the load), for what the step tests at rest
# cannot see: at speed, on a salient motor, this drive's i_d = 0 does not survive a fast or
# large set-point. Its PI loops have no decoupling, so n_p ω L_q Δi_q pushes i_d aside for
# a moment, and once the voltage vector reaches u_dc/√3 the vector is scaled down and i_d
# escapes; eq. 4's (L_d − L_q)·i_d then cancels the magnet flux. On the robustness
# harness's adversarial plant (R_s, L_d, ψ, J_m × 0.7, L_q, b, F_c × 1.3, load × 1.5) a
# held set-point of 240 A reaches 0.050 m/s, 300 A only 0.040 m/s and 400 A 0.029 m/s
# (i_d 7, 13, 18 A, the voltage at its limit; the quintic peaks at 0.047 m/s), while the
# trajectory needs 212 A and 132 V at most and a best-effort run tracks it (RMS 0.03 mm):
# `python tools/pmsm_feasibility.py pmsm_linear_eda_cst --scale R_s=0.7,L_d=0.7,L_q=1.3,
# psi=0.7,J_m=0.7,b_m=1.3,J_load=0.872,b_load=1.3,F_c=1.3,load=1.481 --set-points
# 240,300,400 --run`. With 0.2 mm units and 400 A that plant failed (RMS 169× nominal,
# i_q_ref at 400 A 59 % of cycles): the 200 1/s velocity layer answered each i_d dip with a
# larger set-point until it latched at the limit at 0.029 m/s. Either change alone is not
# enough (0.5 mm with 400 A: RMS 61×; 0.2 mm with 240 A: RMS 3.8×, i_q_ref at its limit
# 30 %); both pass the harness. The price is the nominal accuracy: RMS 0.15 mm, max
# 0.18 mm (0.06 / 0.07 mm in 0.2 mm units), still under the paper's ~1 mm.
# What `grc-hil advise profiles/pmsm_linear_eda_cst.yaml` measures and would choose (0.1 mm units; not used, see above):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 x_L: α = 1 m/s per m/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 xdot_L: α = 0.002234 m/s/s per A from u1, decay 2.6 1/s, delay 1 samples, fit R² 0.947
# bandwidths ½k·α in its units [1/s]: x1 17.5, x2 391
# margins: spacing ratios 22 (≥ 3); innermost g·dt 0.391 of its limit 1; closed-loop radius 0.9819
#   x2 stays stable with its α × [0.1, 2.5]
#   the spacing allows the position layer's k0 up to 261 (½k0 ≤ x2's bandwidth / 3)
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
  x1: {name: x_L, unit: 0.5 mm, signal: position, scale: 2000.0}
  x2: {name: xdot_L, unit: 0.5 mm/s, signal: velocity, scale: 2000.0}
controls:                     # u0 in x2's unit; u1 the drive's current set-point in A
  u0: {unit: 0.5 mm/s, u_min: -160.0, u_max: 160.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±8 cm/s
  u1: {unit: A, u_min: -240.0, u_max: 240.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,   # the motor's nominal current
       command: i_q_ref, safe: 0.0}
reference:                    # Jazar ch. 13 quintic, rest to rest: 0 → 10 cm in 4 s (in 0.5 mm)
  kind: quintic
  q0: 0.0
  q1: 200.0
  duration: 4.0
  t0: 0.5
  error_state: x1
plant:                        # emulator only: the controller never reads this section
  preset: pmsm_linear_eda     # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
  step_s: 6.25e-5             # 16 kHz: the drive's current loop runs every sub-step
  params: {current_loop: true, current_bandwidth_hz: 800.0}
