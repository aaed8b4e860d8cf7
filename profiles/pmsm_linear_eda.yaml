# Experiment 1 of the paper: a linear EDA, PMSM through a 5:1 gear and a 10 mm ball screw,
# lifting against a 73 kN load, quintic rest-to-rest trajectory, GRC at 1 kHz with the
# paper's gains (k = 35, ε = 1, γ = 0.001, δ = 0.01 in every subsystem).
#
# Scaling. GRC drops the derivative of each virtual control, so an inner layer must be
# faster than the one it serves (see tests/test_grc.py). With the paper's k in every layer
# the state units set the layer bandwidths: x in cm gives the position layer
# ½k = 17.5 1/s; the current state in units of 33.3 A (scale 0.03) gives the velocity
# layer ≈ 130 1/s and the q-current layer ≈ 440 1/s, under the 1 kHz sampling limit.
# The d axis has no outer layer to serve and must hold i_d = 0 against the n_p·ω·L_q·i_q
# coupling with a proportional law, so it gets the stiffest scale the sampling allows:
# i_d in units of 10 A gives ½k·s/L_d ≈ 1460 1/s (1.46 per sample; the discrete loop
# stays stable down to L_d ≈ 0.73 × nominal). At 50 A units, 3 of 8 plants perturbed by
# ±20 % lost tracking (RMS 3.5–4.8 cm; `grc-hil reproduce`); at 10 A units none does.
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
  x3: {name: i_q, unit: 33.3 A, signal: {park: q, a: i_a, b: i_b, angle: theta_e}, scale: 0.03}
  x4: {name: i_d, unit: 10 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.1}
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
  # grc-hil tune pmsm_linear_eda --controller pid --budget 120 --seed 1
  # on the built-in via-point quintic (60 % out, hold, back to 20 %), not the reported one;
  # cost J = RMS(e)/y_ref + 1e-4·RMS(command rate/span): 0.01066 (start 0.01169)
  pid: {n: 10.0, k: 5.547, ti: 0.01231, td: 0.0005808, b: 0.6722, aux_k: 23.36, aux_ti: 0.01673}
plant:                       # emulator only: the controller never reads this section
  preset: pmsm_linear_eda    # grc_hil/plants/presets/pmsm_linear_eda.yaml, sources inside
  params:
    # A non-salient (surface-magnet) motor: L_d = L_q. With the preset's salient
    # L_d = 0.37 mH, a voltage-commanded d axis at 1 kHz cannot hold i_d = 0 against the
    # n_p·ω·L_q·i_q coupling, and the (L_d − L_q)·i_d term of eq. 4 then cancels most of
    # the magnet flux; `grc-hil sim pmsm_rotary_eda` keeps that salient set.
    L_d: 1.2e-3
