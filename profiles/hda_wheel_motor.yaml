# Experiment 2 of the paper: a valve-controlled hydraulic motor (Danfoss OMSS class)
# driving one wheel (0.85 m radius, 17.7 gear ratio) of a 5.5 t mobile robot, with spool
# dynamics (Table 1, HDA with valve dynamics), GRC at 1 kHz with the paper's gains
# (k = 3, ε = 1, γ = 0.001, δ = 0.01), and a joystick-like velocity reference.
#
# Scaling. States are taken at the ground: x1 = travel, x2 = ground speed, both in cm
# (scale r/N·100 = 0.85/17.7·100 from the motor encoder). The pressure and spool units are
# `grc-hil advise`'s (README "Scaling advisor"; it keeps the profile's own x1/x2 unit, in
# which the reference, the figures and the baselines' tunings are). The hand-set units this
# profile had before (P_l in 2 MPa, the spool in 200 µm) put the pressure layer at ½k·α ≈
# 1700 1/s (1.7 per sample), 15× *above* the spool layer serving it (≈ 120 1/s): RMS
# 0.48 cm/s nominal, but with 2× the displacement (and on 2 of the 32 harness plants) the
# spool reference and the pressure reference sat at their limits half the run and the
# speed error grew 20–33× (the valve command itself never reached ±10 V, and it is not
# the actuator's limit: at 2× D the valve held at +10 V open loop drives the wheel at
# ≈ 2.0 m/s, on the grade too, against the 1.2 m/s asked). The advised units put the
# spool layer at 0.79 per sample, the pressure layer 4× and the speed layer 4.2× slower
# again; every case of the robustness harness passes. The advisor's fit of the pressure
# layer is poor (it warns: the orifice flow is far from linear in a step from rest), so its
# measured gain is not to be trusted; the harness is the evidence that the units hold.
# Virtual limits: the proportional spool layer opens the spool in proportion to the
# pressure error, so at a low load pressure a full opening needs a pressure reference
# beyond the supply: u1 may ask for ±59 MPa (in the old units ±18 MPa did as much: 1 MPa
# of error opened 150 µm there, 17 µm here), and u2, the spool reference, twice the
# 0.5 mm travel (the spool layer holds a standing error; at ±0.5 mm the valve would never
# open fully).
# The advisor keeps each virtual limit able to drive the next control to its limit where
# the profile's did.
# Scales chosen by `grc-hil advise hda_wheel_motor --out profiles/hda_wheel_motor.yaml` from step tests (no plant model):
# measured layer gains (physical units, ± step trials around the neutral):
#   x1 s_ground: α = 1 rad/s per rad/s from x2 (by construction), decay 0 1/s, delay 0 samples, fit R² 1.000
#   x2 v_ground: α = 2.562e-06 rad/s/s per Pa from x3, decay 0.805 1/s, delay 0 samples, fit R² 0.998
#   x3 P_l: α = 1.15e+13 Pa/s per m from x4, decay 56.7 1/s, delay 0 samples, fit R² -1.653
#   x4 W_x_v: α = 0.01545 m/s per V from u3, decay 309 1/s, delay 0 samples, fit R² 0.863
# bandwidths ½k·α in the chosen units [1/s]: x1 1.5, x2 47.3, x3 198, x4 788
# margins: spacing ratios 32, 4.2, 4 (≥ 3); innermost g·dt 0.788 of its limit 2.02; closed-loop radius 0.9977
#   x2 stays stable with its α × [0.1, 10]
#   x3 stays stable with its α × [0.1, 10]
#   x4 stays stable with its α × [0.1, 2.5]
#   the spacing allows the position layer's k0 up to 31.6 (½k0 ≤ x2's bandwidth / 3)
#   g2 / (g0 + α/g1) = 91.3 (> 1 needed)
# warning: x3 (P_l): the first-order fit explains its step response poorly (R² -1.65 < 0.8); its gain and the scale built on it are unreliable
# rate_ok: True
name: hda_wheel_motor
description: Valve-controlled hydraulic motor driving a wheel of a 5.5 t robot (Experiment 2)
kind: hda_motor_valve
motion: rotary
rate_hz: 1000
signals:
  position: {unit: rad, max_age_ms: 5}       # motor shaft encoder
  velocity: {unit: rad/s, max_age_ms: 5}
  p_a: {unit: Pa, max_age_ms: 5}
  p_b: {unit: Pa, max_age_ms: 5}
  spool: {unit: m, max_age_ms: 5}            # spool LVDT
states:
  x1: {name: s_ground, unit: cm, signal: position, scale: 4.80226}      # 100·0.85/17.7
  x2: {name: v_ground, unit: cm/s, signal: velocity, scale: 4.80226}
  x3: {name: P_l, unit: 2.56e+06 Pa, signal: {difference: [p_a, p_b]}, scale: 3.9e-7}
  x4: {name: W_x_v, unit: 2.94e-05 m, signal: spool, scale: 34000.0}
controls:
  u0: {unit: cm/s, u_min: -50.0, u_max: 50.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 2.56e+06 Pa, u_min: -23.0, u_max: 23.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}   # ±59 MPa
  u2: {unit: 2.94e-05 m, u_min: -34.0, u_max: 34.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}    # ±1 mm
  u3: {unit: V, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
       command: valve, safe: 0.0}
reference:
  # A joystick-like ground-speed program (cm/s): pushes, holds, a reversal through zero,
  # a fast stop, creeping and a second reversal; ramps are lever movements (0.3–2 s).
  # `grc-hil sim hda_wheel_motor --joystick tests/data/joystick/exp2_session.jsonl`
  # replays a recorded human session instead.
  kind: velocity
  error_state: x2
  limits: {v_max: 150.0, a_max: 100.0}
  points:
    - [0.0, 0.0]
    - [1.0, 0.0]
    - [1.5, 50.0]
    - [8.0, 50.0]
    - [10.0, 120.0]
    - [18.0, 120.0]
    - [19.0, 60.0]
    - [24.0, 60.0]
    - [26.0, -60.0]
    - [33.0, -60.0]
    - [33.4, 0.0]
    - [36.0, 0.0]
    - [36.3, 30.0]
    - [42.0, 30.0]
    - [44.0, 100.0]
    - [50.0, 100.0]
    - [51.5, -40.0]
    - [57.0, -40.0]
    - [58.0, 10.0]
    - [62.0, 10.0]
    - [63.0, 0.0]
    - [65.0, 0.0]
controllers:                 # baselines (issue: reproduce); GRC keeps the paper's gains above
  # Each: grc-hil tune hda_wheel_motor --controller NAME --budget 120 --seed 1, on the
  # built-in 24 s velocity program (not the reported one);
  # cost J = RMS(e)/y_ref + 1e-4·RMS(command rate/span), y_ref = 108.
  # pid: 0.03173, the search found nothing better than the defaults
  pid: {k: 1.0, ti: 1.0, td: 0.0, n: 10.0, b: 1.0, c: 0.0, anti_windup: true, direction: 1}
  # mfac and bsmc: grc-hil tune hda_wheel_motor --controller NAME --budget 120 --seed 1,
  # whose cost also holds the fraction of cycles at a command limit under 10 %
  # (+ 10·max(0, sat − 0.1)); the tunings found without that term sat at the valve limit
  # 84 % (MFAC) and 45 % (BSMC) of the reported run.
  # mfac: 0.05853 (start 7.368)
  mfac: {phi0: 7.765, eta: 0.01, rho: 0.2223, decimation: 50, lam: 7.354, mu: 8.281e-05}
  # bsmc: 0.03413 (start 0.03637, the tuning it had in the hand-set units of before)
  bsmc: {c: 2.714, c_ratio: 4.68, tau_f: 0.01778, tde: true, g: [44.26, 12.08, 298.7],
         phi: 12.56, eta: 48.3}
plant:                       # emulator only: the controller never reads this section
  preset: hda_wheel_motor    # grc_hil/plants/presets/hda_wheel_motor.yaml, sources inside
