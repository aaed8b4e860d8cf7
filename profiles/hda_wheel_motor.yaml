# Experiment 2 of the paper: a valve-controlled hydraulic motor (Danfoss OMSS class)
# driving one wheel (0.85 m radius, 17.7 gear ratio) of a 5.5 t mobile robot, with spool
# dynamics (Table 1, HDA with valve dynamics), GRC at 1 kHz with the paper's gains
# (k = 3, ε = 1, γ = 0.001, δ = 0.01), and a joystick-like velocity reference.
#
# Scaling. States are taken at the ground: x1 = travel, x2 = ground speed, both in cm
# (scale r/N·100 = 0.85/17.7·100 from the motor encoder). With ½k = 1.5 per layer, P_l in
# units of 2 MPa and the spool in units of 200 µm make the pressure and spool layers fast
# enough to serve the speed layer yet keep the spool loop's discrete pole inside the unit
# circle from 200 Hz up (e^{−h/τ_v} − (1 − e^{−h/τ_v})·½k·(spool per volt)). Measured with
# `grc-hil sim` over 20 s: at 1 kHz RMS 0.48 cm/s (1 MPa / 50 µm units: 0.81, with the
# valve chattering), at 200 Hz 0.48 cm/s (1 MPa / 50 µm: 1.03 with the valve saturated
# 47 % of the time), and on all 8 perturbed plants of `grc-hil reproduce` 0.39–0.62.
# u2, the spool reference, may ask for twice the 0.5 mm travel: the proportional spool
# layer holds a standing error, and at ±0.5 mm the valve would never open fully.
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
  x3: {name: P_l, unit: 2 MPa, signal: {difference: [p_a, p_b]}, scale: 5.0e-7}
  x4: {name: W_x_v, unit: 200 µm spool, signal: spool, scale: 5000.0}
controls:
  u0: {unit: cm/s, u_min: -50.0, u_max: 50.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 2 MPa, u_min: -9.0, u_max: 9.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: 200 µm spool, u_min: -5.0, u_max: 5.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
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
  # bsmc: 0.03408 (start 3.429)
  bsmc: {c: 9.019, c_ratio: 3.313, tau_f: 0.02512, tde: true, g: [44.26, 24.11, 149.7],
         phi: 5.0, eta: 96.38}
plant:                       # emulator only: the controller never reads this section
  preset: hda_wheel_motor    # grc_hil/plants/presets/hda_wheel_motor.yaml, sources inside
