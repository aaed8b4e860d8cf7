# PMSM rotary EDA: a 4-pole-pair PMSM through a 10:1 gearbox swinging an arm against
# 100 N·m ± 20 N·m (gravity-like). The preset keeps the salient motor (L_d 0.52 mH,
# L_q 1.26 mH). GRC with the paper's EDA gains (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every
# layer, the integral layers' too) at 1 kHz, the paper's rate; quintic 0 → 3 rad in 1.5 s
# (peak 3.75 rad/s). Not a paper experiment: the gains are the paper's.
#
# Integral layers (README "Readings of the paper", a departure from Table 1), as
# pmsm_linear_eda: z_I = C·∫(x_j − x_jd) dt, u_I = −½(k + εχ̂_I)·z_I, z_j = x_j − x_jd −
# Sat(u_I), u_{j−1} = −½(k + εχ̂)·z_j − z_I, on i_q (C = 4) and on i_d (C = 20). Without
# them the current layers are proportional and their stiffness is capped by the sampling
# (g·dt = ½k·s·α < 2 with α = 1/L): the d layer lets i_d = n_p ω L_q i_q / (½k·s_4 + R)
# through, and with L_d < L_q eq. 4's (L_d − L_q)·i_d term takes torque away; the q layer
# lags its demand by its voltage over ½k·s_3. So this profile ran at 4 kHz: at 1 kHz with
# the proportional layers (s_3 = 0.06, s_4 = 0.03) the robustness harness's adversarial
# plant (R_s, L_q, J, b, F_c × 1.3, L_d, ψ × 0.7, load × 1.5) failed at RMS 58× nominal,
# u1 (the i_q demand) at its ±60 A limit 46 % of cycles, i_d at 14 A and the q layer 10-17 A
# behind its demand, although the arm needs 50 A at most there (`python
# tools/pmsm_feasibility.py pmsm_rotary_eda --scale R_s=1.3,L_d=0.7,L_q=1.3,psi=0.7,
# J_m=1.3,b_m=1.3,J_load=1.3,b_load=1.3,F_c=1.3,load=1.5 --run`). With the pair,
# Sat(u_I) settles at what the proportional layer would let through and −z_I supplies the
# voltage, so i_d returns to 0 and i_q to its set-point. The 60 A limit stays.
#
# Units. The current layers keep the g·dt they had at 4 kHz (s_3, s_4 a quarter of
# 0.2, 0.12): i_q in 20 A (q layer ½k·s_3/L_q ≈ 790 1/s, g·dt 0.78), i_d in 33.3 A (d layer
# ≈ 1220 1/s, g·dt 1.2, the stiffest the sampling allows / 1.6, as `grc-hil advise`
# picks it: it advises s_3 0.051, s_4 0.032 here). x1 and x2 in 0.5 rad (the position
# error falls as s_1/s_3 grows: the load's offset is u1 over the outer layers' gain): the
# velocity layer at ½k·α_2·s_1/s_3 ≈ 1600-2000 1/s, above the q layer, against the
# README's rule of thumb; the q layer's integral carries it (without it the adversarial
# plant fails, below) and the harness, not the spacing, is the evidence. The advisor,
# which spaces the velocity layer 3× below the q layer, would put x1, x2 in 5 rad (s_1 =
# 0.2): RMS 14.5 mrad. The integral layers' u_I are limited to ±9.7 in x_j's unit
# (through ½k, 170 V, what the voltage can give).
#
# Figures (`grc-hil sim pmsm_rotary_eda --seed 0 --bus inproc --json`): RMS 1.45 mrad, max
# 1.92 mrad (x1 units: 0.00291 / 0.00384), i_d peak 0.8 A while moving (at 4 kHz with the
# proportional layers: RMS 2.59 mrad, max 3.37 mrad, i_d 2.0 A).
#
# Robustness: passes the harness, `python -c "from grc_hil.analysis import robustness as
# rb; from grc_hil.config.profile import load_profile; print(rb.summary_row(rb.harness(
# load_profile('pmsm_rotary_eda'), 'grc', n=32, search=True, jobs=2)))"` (about 8 s):
# 32/32 plants (the worst at RMS 2.0×), the adversarial plant (R_s, L_q, J_m, b_m, J_load,
# b_load, F_c × 1.3, L_d, ψ × 0.7, load × 1.5, the one that failed at 58×) at RMS 2.2×, max
# 2.1× nominal, no command or virtual control at a limit; inertia ×2 (RMS 1.0×) and noise ×3
# with 16-bit quantisation (1.0×) pass; half rate is not run (the linearised layers do not
# allow 500 Hz with these scales).
# How the design was chosen, each on that harness (everything else as here): without the
# i_q pair the adversarial plant fails (RMS 35×, max 69×, u1 at its limit 31 %), without
# the i_d pair too (RMS 18×, max 43×); C_q = 2, 4, 8 pass, 12 fails (u1 limit-cycles, 828
# switches); C_d = 10, 20, 40, 60 pass, 80 makes the d pair unstable (½k·C_d·dt = 1.4);
# s_1 = 1, 1.25, 2, 2.5 pass (RMS 2.9, 2.3, 1.45, 1.16 mrad), 3 fails (u1 limit-cycles,
# 1008 switches), and with C_q = 8 already 2.5 fails. At 500 Hz (s_3, s_4 halved again)
# the same layers pass only with s_1 = 0.5 (RMS 2.9 mrad, worse than 4 kHz was); s_1 = 0.75
# fails (u1 limit-cycles), so 1 kHz is the lowest rate that passes and tracks as well.
# Margin the harness does not probe: one more sample of delay (1 ms), the probe of `grc-hil
# advise`'s closed-loop check (grc_hil/analysis/refine.py), gives RMS 9.1× nominal (12.9
# mrad) on its test trajectory, u1 at its limit 80 % and limit-cycling, u_d limit-cycling;
# the step tests' own x1 0.2, x4 0.032 fail it on u_d. The harness varies no delay and the
# step tests see no latency of the drive's own, so in `grc-hil advise pmsm_rotary_eda` it is
# a margin probe: the advice gives back these scales with a warning that they do not hold
# it (`python tools/advise_audit.py pmsm_rotary_eda --plants 32 --search`: reproduced). The velocity layer above the q layer and the d
# layer at g·dt 1.2 make this design accurate, and the delay breaks them; the 4 kHz
# proportional profile failed the same probe at two more samples (0.5 ms). The setting
# that holds it at 1 kHz is x1, x2 in 2 rad (s_1 = 0.5) and i_d in 50 A (s_4 = 0.02, g·dt
# 0.8): it passes the harness too (32/32, adversarial RMS 2.2×) and the delay and gain
# probes, at RMS 5.8 mrad, max 7.8 mrad nominal (2.2× what 4 kHz tracked).
name: pmsm_rotary_eda
description: PMSM rotary EDA, 10:1 gearbox, 100 N·m swing-arm load (salient motor)
kind: pmsm_rotary
motion: rotary
rate_hz: 1000
signals:                     # as the drive reports them (SI, load side); max age before FAULT
  position: {unit: rad, max_age_ms: 5}
  velocity: {unit: rad/s, max_age_ms: 5}
  i_a: {unit: A, max_age_ms: 5}
  i_b: {unit: A, max_age_ms: 5}
  theta_e: {unit: rad, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: theta, unit: 0.5 rad, signal: position, scale: 2.0}
  x2: {name: omega, unit: 0.5 rad/s, signal: velocity, scale: 2.0}
  x3: {name: i_q, unit: 20 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.05,
       integral: 4.0}          # z_I = 4·∫(x3 − Sat(u1)) dt, its law ui3
  x4: {name: i_d, unit: 33.3 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.03,
       integral: 20.0}         # z_I = 20·∫(x4 − 0) dt, its law ui4
controls:                    # u_v limits in the unit shown; real inputs in volts
  u0: {unit: 0.5 rad/s, u_min: -40.0, u_max: 40.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # arm speed ±20 rad/s
  u1: {unit: 20 A, u_min: -3.0, u_max: 3.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}    # ±60 A
  u2: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_q, safe: 0.0}      # |u_dq| ≤ u_dc/√3 = 173 V
  u3: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_d, safe: 0.0}
  # the integral layers (the 1-2 pair form, README "Readings of the paper"); limits in x_j's
  # unit: ½k·9.7 = 170 V, what the voltage can give
  ui3: {unit: 20 A, u_min: -9.7, u_max: 9.7, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
  ui4: {unit: 33.3 A, u_min: -9.7, u_max: 9.7, k: 35, eps: 1, gamma: 0.001, delta: 0.01}
reference:                   # quintic rest to rest at the arm
  kind: quintic
  q0: 0.0
  q1: 6.0                    # 3 rad
  duration: 1.5
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_rotary_eda    # grc_hil/plants/presets/pmsm_rotary_eda.yaml, sources inside
