# PMSM rotary EDA: a 4-pole-pair PMSM through a 10:1 gearbox swinging an arm against
# 100 N·m ± 20 N·m (gravity-like). The preset keeps the salient motor (L_d 0.52 mH,
# L_q 1.26 mH). GRC with the paper's EDA gains (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every
# subsystem) at 4 kHz; quintic 0 → 3 rad in 1.5 s (peak 3.75 rad/s). Not a paper experiment:
# the rate is this profile's choice (a 250 µs EtherCAT cycle), the gains are the paper's.
#
# Rate. Without an integrator the current layers are proportional and their stiffness is
# capped by the sampling (g·dt = ½k·s·α < 2 with α = 1/L). The i_d layer answers the
# n_p·ω·L_q·i_q coupling with u_d = −½k·s_4·i_d only, so i_d = n_p ω L_q i_q / (½k·s_4 + R)
# gets through, and with L_d < L_q eq. 4's (L_d − L_q)·i_d term takes torque away. At 1 kHz
# (s_3 = 0.06, s_4 = 0.03, the old setting) the robustness harness's adversarial plant
# (R_s, L_q, J, b, F_c × 1.3, L_d, ψ × 0.7, load × 1.5) failed: RMS 58× nominal, u1 (the i_q
# demand) at its ±60 A limit 46 % of cycles, while the arm needs 50 A at most there
# (`python tools/pmsm_feasibility.py pmsm_rotary_eda --scale R_s=1.3,L_d=0.7,L_q=1.3,psi=0.7,
# J_m=1.3,b_m=1.3,J_load=1.3,b_load=1.3,F_c=1.3,load=1.5 --run`: i_q peak 50 A, |u_dq| 19 V
# of 173 V; an ideal drive clipped to 60 A tracks it, RMS 1.9 mrad): i_d rose to 14 A (24 %
# of the magnet torque gone) and the q layer lagged its demand by 10-17 A. So the case is
# within the actuator and the 60 A limit stays; what was short was the layers' stiffness at
# 1 kHz. At 2 kHz with the advisor's scales the case passes by 1 % (max 4.96× nominal);
# at 3 and 4 kHz with room (harness score 0.70, where 1 fails): this profile runs at 4 kHz.
# `grc-hil advise profiles/pmsm_rotary_eda.yaml` chooses the scales (block below): x1 and x2
# in units of 0.2 rad, the velocity layer spaced 3.1 below the q-current layer (the README's
# g2 > g0 + 1/g1 with room), the q-current layer at g·dt 0.78 (limit 2), i_d at g·dt 1.2 (the
# stiffest the sampling allows / 1.6). i_d through the move peaks at 2.0 A (5.4 A at 1 kHz);
# position RMS 2.6 mrad, max 3.4 mrad (4.9 / 7.0 mrad at 1 kHz). The harness passes
# (README "Robustness harness").
# Scales chosen by `grc-hil advise profiles/pmsm_rotary_eda.yaml` from step tests (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 theta: α = 1 rad/s per rad/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 omega: α = 2.298 rad/s/s per A from x3, decay 39.5 1/s, delay 0 samples, fit R² 1.000
#   x3 i_q: α = 885.3 A/s per V from u2, decay 147 1/s, delay 0 samples, fit R² 1.000
#   x4 i_d: α = 2290 A/s per V from u3, decay 301 1/s, delay 0 samples, fit R² 0.836
# bandwidths ½k·α in the chosen units [1/s]: x1 17.5, x2 1.01e+03, x3 3.1e+03, x4 4.81e+03
# margins: spacing ratios 57, 3.1 (≥ 3); innermost g·dt 0.775 of its limit 2; closed-loop radius 0.9957
#   x4 holds a constant: g·dt 1.2 (the stiffest the sampling allows / 1.6)
#   x2 stays stable with its α × [0.1, 8.4]
#   x3 stays stable with its α × [0.1, 2.6]
#   x4 stays stable with its α × [0.1, 1.7]
#   the spacing allows the position layer's k0 up to 670 (½k0 ≤ x2's bandwidth / 3)
#   g2 / (g0 + α/g1) = 176 (> 1 needed)
# rate_ok: True
name: pmsm_rotary_eda
description: PMSM rotary EDA, 10:1 gearbox, 100 N·m swing-arm load (salient motor)
kind: pmsm_rotary
motion: rotary
rate_hz: 4000
signals:                     # as the drive reports them (SI, load side); max age before FAULT
  position: {unit: rad, max_age_ms: 5}
  velocity: {unit: rad/s, max_age_ms: 5}
  i_a: {unit: A, max_age_ms: 5}
  i_b: {unit: A, max_age_ms: 5}
  theta_e: {unit: rad, max_age_ms: 5}
states:                      # x_j = scale · (signal − offset)
  x1: {name: theta, unit: 0.2 rad, signal: position, scale: 5.0}
  x2: {name: omega, unit: 0.2 rad/s, signal: velocity, scale: 5.0}
  x3: {name: i_q, unit: 5 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.2}
  x4: {name: i_d, unit: 8.33 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.12}
controls:                    # u_v limits in the unit shown; real inputs in volts
  u0: {unit: 0.2 rad/s, u_min: -100.0, u_max: 100.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}   # arm speed
  u1: {unit: 5 A, u_min: -12.0, u_max: 12.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01}    # ±60 A
  u2: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_q, safe: 0.0}      # |u_dq| ≤ u_dc/√3 = 173 V
  u3: {unit: V, u_min: -170.0, u_max: 170.0, k: 35, eps: 1, gamma: 0.001, delta: 0.01,
       command: u_d, safe: 0.0}
reference:                   # quintic rest to rest at the arm
  kind: quintic
  q0: 0.0
  q1: 15.0                   # 3 rad
  duration: 1.5
  t0: 0.5
  error_state: x1
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_rotary_eda    # grc_hil/plants/presets/pmsm_rotary_eda.yaml, sources inside
