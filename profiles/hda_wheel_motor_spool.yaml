# Experiment 2's wheel motor in cascade form: the valve-controlled hydraulic motor and the
# 5.5 t vehicle of hda_wheel_motor.yaml, the proportional valve closing its own spool
# position loop with its onboard electronics (the ±10 V command is the spool set-point,
# x_ref = K_v u / W within the ±0.5 mm full opening). GRC runs layers 1-3 (ground travel,
# ground speed, load pressure) at 1 kHz with the paper's gains (k = 3, ε = 1, γ = 0.001,
# δ = 0.01) and writes Sat(u2), the x4 = W·x_v reference, as the valve's set-point; same
# joystick-like velocity program. The emulator models the valve electronics (plant section;
# assumed data of the class, no datasheet): 50 Hz −3 dB spool bandwidth (the preset's
# τ_v = 3 ms spool is a 53 Hz lag), ζ = 0.707, updated at 5 kHz, its sub-step, a 50 g spool
# driven with at most 20 N, the stops 10 % beyond full opening.
#
# Scaling. x1, x2 as hda_wheel_motor (cm at the ground). P_l in units of 3 MPa, where
# hda_wheel_motor's hand-set units had 2 MPa: without the spool layer between them the pressure layer drives
# the valve directly. Measured with the harness's 6 seeded plants and its variations over
# P_l units {1, 1.4, 2, 2.5, 2.8, 3, 3.3, 4, 8} MPa: at 2.8 MPa and finer the valve
# limit-cycles between ±10 V on some plants (2 MPa: 94 switches on one of six, 2× displacement
# too); at 3.3 MPa and coarser the pressure layer is too soft for 2× inertia (RMS 3.1×
# nominal at 3.3 MPa, 45× on plants at 4 MPa) and u1 sits at its limit; 3 MPa passed them all.
# `grc-hil advise` proposes 1.04 rad (x1, x2) and 7.1 MPa (x3), i.e. coarser units; not
# taken. Full program (`grc-hil sim hda_wheel_motor_spool --json`): RMS 0.40 cm/s, max
# 2.6 cm/s (hda_wheel_motor: 0.48, 3.2 in its hand-set units; 0.54, 3.1 advised). Robustness harness (32 plants, search,
# variations): 32/32 plants, every variation passes (2× inertia, 2× displacement, both,
# noise ×3, 500 Hz); the adversarial plant (D × 1.3, V × 0.7, β_e × 1.3: a hydraulic spring
# 3× stiffer, C_d × 1.3) makes the valve limit-cycle (86 switches, at a limit 27 %,
# RMS 4.1× nominal).
name: hda_wheel_motor_spool
description: Experiment 2's wheel motor, the valve closing its own spool loop (cascade form)
kind: hda_motor_valve
closed_by_device: x4          # the valve's electronics close the spool; GRC's u2 is its set-point
motion: rotary
rate_hz: 1000
signals:
  position: {unit: rad, max_age_ms: 5}       # motor shaft encoder
  velocity: {unit: rad/s, max_age_ms: 5}
  p_a: {unit: Pa, max_age_ms: 5}
  p_b: {unit: Pa, max_age_ms: 5}
states:
  x1: {name: s_ground, unit: cm, signal: position, scale: 4.80226}      # 100·0.85/17.7
  x2: {name: v_ground, unit: cm/s, signal: velocity, scale: 4.80226}
  x3: {name: P_l, unit: 3 MPa, signal: {difference: [p_a, p_b]}, scale: 3.33333e-7}
controls:
  u0: {unit: cm/s, u_min: -50.0, u_max: 50.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u1: {unit: 3 MPa, u_min: -6.0, u_max: 6.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}
  u2: {unit: V, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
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
plant:                       # emulator only: the controller never reads this section
  preset: hda_wheel_motor    # grc_hil/plants/presets/hda_wheel_motor.yaml, sources inside
  step_s: 2.0e-4             # 5 kHz: the valve electronics update every sub-step
  params: {spool_loop: true, spool_bandwidth_hz: 50.0, spool_damping: 0.7071,
           spool_mass: 0.05, spool_force_max: 20.0}
