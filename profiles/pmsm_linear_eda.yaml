# Experiment 1 of the paper: a linear EDA, PMSM through a 5:1 gear and a 10 mm ball screw,
# lifting against a 73 kN load, quintic rest-to-rest trajectory, GRC with the paper's gains
# (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every subsystem), on the preset's salient motor
# (L_d = 0.37 mH, L_q = 1.2 mH).
#
# Rate: 6 kHz, not the paper's 1 kHz. The d axis has no outer layer to serve: GRC holds
# i_d = 0 with a proportional law against the n_p·ω·L_q·i_q coupling (≈ 45 V at the
# quintic's peak speed), so the i_d it lets through is that voltage over ½k·s_4, and s_4
# is capped by the sampling (g·dt = ½k·s_4·dt/L_d below 2). Each i_d ampere takes
# (L_q − L_d)·i_d from the magnet flux of eq. 4. `python tools/exp1_rates.py --rates
# 1000,2000,4000,5000,6000,8000,10000` sets s_4 at g·dt = 1.25 with the 1/L_d the advisor's
# step test measures (3.2e3 A/s per V), every other setting as here:
#
#   rate     s_4      RMS error   max error   peak |i_d|
#   1 kHz    0.022    50 mm       78 mm       73 A     fails: the flux collapses, u1 saturates
#   2 kHz    0.044    37 mm       59 mm       73 A     fails
#   4 kHz    0.089    14 mm       27 mm       70 A     fails
#   5 kHz    0.111    6.2 mm      14 mm       70 A     fails
#   6 kHz    0.133    0.14 mm     0.23 mm     36 A     tracks: the lowest rate that does
#   8 kHz    0.178    0.13 mm     0.19 mm     23 A
#  10 kHz    0.222    0.13 mm     0.18 mm     18 A
#
# So GRC holds this motor's i_d through the rate and the stiffest i_d scale the sampling
# allows, not at 1 kHz. The other layers keep the scales that served at 1 kHz: x in cm
# gives the position layer ½k = 17.5 1/s; i_q in units of 33.3 A the velocity layer
# ≈ 130 1/s and the q-current layer ≈ 440 1/s; i_d in units of 7.69 A (s_4 = 0.13) gives
# ½k·s_4/L_d ≈ 6100 1/s, g·dt ≈ 1.0 at 6 kHz.
#
# Robustness: this profile does not pass the harness, and no rate the loop supports makes
# it. The i_d let through, n_p ω L_q i_q / (½k·s_4 + R), costs (L_q − L_d)·i_d of eq. 4's
# flux, so at each speed the torque has a maximum over i_q; one s_4 serves every plant, and
# the sampled layer is stable only while ½k·s_4 < 2·L_d·f_s on the smallest L_d of the box
# (× 0.7). `python tools/pmsm_feasibility.py pmsm_linear_eda --plant-set 32` finds the
# torque short on exactly the 10 of the 32 seeded plants the harness fails (low ψ with
# high L_q/L_d; the most demanding needs ½k·s_4 at that limit at 17 kHz), and on the
# adversarial plant (L_d, R_s, ψ × 0.7, L_q, J_m, b, F_c × 1.3, load × 1.5: RMS 332×
# nominal) the torque reachable is 15 % of the need from 6.5 mm/s on, which would take
# 29 kHz; `rate_hz` stops at 10 kHz, where that plant still fails (RMS 300×). The actuator
# itself can do it: the trajectory needs 229 A and 135 V there, and a best-effort run
# with the drive holding i_d = 0 tracks to 0.03 mm (`... --scale R_s=0.7,L_d=0.7,L_q=1.3,
# psi=0.7,J_m=1.3,b_m=1.3,J_load=1.148,b_load=1.3,F_c=1.3,load=1.5 --grc-d --run`). That
# is the cascade form, `pmsm_linear_eda_cst`, which passes. The gains stay the paper's.
name: pmsm_linear_eda
description: PMSM linear EDA via ball screw, 73 kN load (Experiment 1)
kind: pmsm_linear
motion: linear
rate_hz: 6000
signals:                     # as the drive reports them (SI); max age before FAULT
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  i_a: {unit: A, max_age_ms: 5}
  i_b: {unit: A, max_age_ms: 5}
  theta_e: {unit: rad, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: x_L, unit: cm, signal: position, scale: 100.0}
  x2: {name: xdot_L, unit: cm/s, signal: velocity, scale: 100.0}
  x3: {name: i_q, unit: 33.3 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.03}
  x4: {name: i_d, unit: 7.69 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.13}
controls:                    # u_v limits in the unit shown; real inputs in volts
  u0: {unit: cm/s, u_min: -8.0, u_max: 8.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 33.3 A, u_min: -12.0, u_max: 12.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_q, safe: 0.0}
  u3: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_d, safe: 0.0}
reference:                   # Jazar ch. 13 quintic, rest to rest: 0 → 10 cm in 4 s
  kind: quintic
  q0: 0.0
  q1: 10.0
  duration: 4.0
  t0: 0.5
  error_state: x1
controllers:                 # baselines (issue: reproduce); GRC keeps the paper's gains above
  # grc-hil tune pmsm_linear_eda --controller pid --budget 60 --seed 1 (at 6 kHz)
  # on the built-in via-point quintic (60 % out, hold, back to 20 %), not the reported one;
  # cost J = RMS(e)/y_ref + 1e-4·RMS(command rate/span) + 10·max(0, sat − 0.1):
  # 0.01596 (start 0.01661)
  pid: {n: 10.0, k: 5.547, ti: 0.01231, td: 0.0005808, b: 0.4722, aux_k: 23.36, aux_ti: 0.0666}
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_linear_eda    # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
