# Experiment 1 of the paper: a linear EDA, PMSM through a 5:1 gear and a 10 mm ball screw,
# lifting against a 73 kN load, quintic rest-to-rest trajectory, GRC with the paper's gains
# (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every layer, the integral layers' too), at the
# paper's 1 kHz on the preset's salient motor (L_d = 0.37 mH, L_q = 1.2 mH).
#
# How GRC holds i_d = 0: an integral layer outside the d layer, in the form of the paper's
# own subsystem 1-2 pair (eqs. 20–22; README "Readings of the paper", a departure from
# Table 1): z_I = C·∫x4 dt, u_I = −½(k + εχ̂_I)·z_I, z4 = x4 − Sat(u_I),
# u_d = −½(k + εχ̂)·z4 − z_I. The proportional d layer of eq. 21 alone lets through
# i_d = n_p ω L_q i_q / (½k·s_4 + R) (the coupling over its gain), and each ampere takes
# (L_q − L_d)·i_d from eq. 4's magnet flux; at 1 kHz, where the sampling caps s_4 at 0.022
# (g·dt = ½k·s_4·dt/L_d ≈ 1.25, `grc-hil advise`), that is 50 A and the lift stalls. With
# the pair, Sat(u_I) settles at what the proportional layer would let through and −z_I supplies
# the voltage, so i_d returns to 0. i_q gets the same pair (C = 8), which removes the q
# layer's lag behind its set-point (its voltage over ½k·s_3: 26 A on the adversarial plant
# below; nominal RMS 0.116 mm with the d pair alone).
# `python tools/exp1_rates.py` (s_4 at g·dt = 1.25 per rate, everything else as here):
#
#   rate     s_4      current layers   RMS error   max error   peak |i_d|  RMS i_d moving
#   1 kHz    0.022    integral pair    0.088 mm    0.107 mm    15 A        3.6 A
#   1 kHz    0.022    proportional     46 mm       71 mm       53 A        49 A   fails
#   2 kHz    0.045    integral pair    0.088 mm    0.106 mm     6 A        1.3 A
#   2 kHz    0.045    proportional     30 mm       48 mm       50 A        46 A   fails
#   4 kHz    0.089    integral pair    0.088 mm    0.106 mm     4 A        0.9 A
#   4 kHz    0.089    proportional     6.6 mm      14 mm       46 A        39 A   fails
#   6 kHz    0.134    integral pair    0.088 mm    0.106 mm     4 A        0.9 A
#   6 kHz    0.134    proportional     0.14 mm     0.22 mm     36 A        21 A
#
# (Before, this profile ran the proportional layers at 6 kHz with u1 at 400 A: RMS 0.15 mm,
# max 0.24 mm, 22/32 harness plants and the adversarial plant at RMS 332× nominal.)
#
# Units: x in cm (position layer ½k = 17.5 1/s); i_q in 33.3 A (velocity layer ≈ 130 1/s,
# q layer ≈ 440 1/s, its integral ½k·8 = 140 1/s); i_d in 45.5 A (d layer ≈ 1230 1/s, its
# integral ½k·40 = 700 1/s). The integral layers' u_I are limited to ±9.7 in x_j's unit:
# through ½k that asks at most 170 V, what the voltage can give (±4, i.e. 70 V, let i_d
# escape on the adversarial plant below: RMS 211× nominal). i_q's set-point u1 is limited
# to the motor's nominal 240 A (PLANT_PARAMETERS.md: nominal 240 A, limit 400 A; as
# pmsm_linear_eda_cst): with 400 A the velocity layer drives i_q up until u_d needs more
# than n_p ω L_q i_q allows at ±170 V, u_d saturates, i_d escapes and the torque collapses
# (31/32 plants, adversarial RMS 114×, u_d at its limit 39 %).
#
# Robustness: passes the harness, `python -c "from grc_hil.analysis import robustness as
# rb; from grc_hil.config.profile import load_profile; print(rb.summary_row(rb.harness(
# load_profile('pmsm_linear_eda'), 'grc', n=32, search=True, jobs=2)))"` (about 15 s):
# 32/32 plants, the adversarial plant (L_d, ψ, J_m × 0.7, L_q, b_m × 1.3, load × 1.5, R_s
# × 1.07, F_c × 1.25, J_load × 0.87, b_load × 0.86) at RMS 2.3×, max 2.6× nominal,
# inertia ×2 and noise ×3 pass; half rate is not run (the linearised layers do not allow
# 500 Hz). The integral's C was chosen on that harness: C_d = 25 and 30 fail the
# adversarial plant (u1 at its limit 33 %, 28 %), 40 and 50 pass, 60 limit-cycles u_I
# (57 switches); without the i_q pair the adversarial plant fails (RMS 31×, u1 at its
# limit 49 %: i_q lags its 240 A set-point). On that plant at 1 kHz i_d swings about 0 at
# peak speed (RMS 18 A, peak 78 A, n_p ω·dt = 0.44 rad a sample) and the lift still
# tracks (RMS 0.21 mm); at 2 kHz RMS 3.7 A, at 6 kHz 1.2 A, peak 5 A
# (`python tools/exp1_rates.py --rates 1000,2000,6000 --adversarial`).
name: pmsm_linear_eda
description: PMSM linear EDA via ball screw, 73 kN load (Experiment 1)
kind: pmsm_linear
motion: linear
rate_hz: 1000
signals:                     # as the drive reports them (SI); max age before FAULT
  position: {unit: m, max_age_ms: 5}
  velocity: {unit: m/s, max_age_ms: 5}
  i_a: {unit: A, max_age_ms: 5}
  i_b: {unit: A, max_age_ms: 5}
  theta_e: {unit: rad, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: x_L, unit: cm, signal: position, scale: 100.0}
  x2: {name: xdot_L, unit: cm/s, signal: velocity, scale: 100.0}
  x3: {name: i_q, unit: 33.3 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.03,
       integral: 8.0}          # z_I = 8·∫(x3 − Sat(u1)) dt, its law ui3
  x4: {name: i_d, unit: 45.5 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.022,
       integral: 40.0}         # z_I = 40·∫(x4 − 0) dt, its law ui4
controls:                    # u_v limits in the unit shown; real inputs in volts
  u0: {unit: cm/s, u_min: -8.0, u_max: 8.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 33.3 A, u_min: -7.2, u_max: 7.2, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # ±240 A, the motor's nominal
  u2: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_q, safe: 0.0}
  u3: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_d, safe: 0.0}
  # the integral layers (the 1-2 pair form, README "Readings of the paper"); limits in x_j's
  # unit: ½k·9.7 = 170 V, what the voltage can give
  ui3: {unit: 33.3 A, u_min: -9.7, u_max: 9.7, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
  ui4: {unit: 45.5 A, u_min: -9.7, u_max: 9.7, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
reference:                   # Jazar ch. 13 quintic, rest to rest: 0 → 10 cm in 4 s
  kind: quintic
  q0: 0.0
  q1: 10.0
  duration: 4.0
  t0: 0.5
  error_state: x1
controllers:                 # baselines (issue: reproduce); GRC keeps the paper's gains above
  # grc-hil tune pmsm_linear_eda --controller pid --budget 60 --seed 1 (at 1 kHz, 7.8 s)
  # on the built-in via-point quintic (60 % out, hold, back to 20 %), not the reported one;
  # cost J = RMS(e)/y_ref + 1e-4·RMS(command rate/span) + 10·max(0, sat − 0.1):
  # 0.1554 (start 6.014: the 6 kHz tuning, at a limit 64 % of the reported run at 1 kHz)
  pid: {n: 10.0, k: 0.5759, ti: 0.008127, td: 6.652e-05, b: 0.5141, aux_k: 8.44, aux_ti: 0.005372}
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_linear_eda    # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
