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
# Scaling (`grc-hil advise hda_wheel_motor_spool`, model-free step tests): the pressure
# layer sees α = 5.8e8 Pa/s per V through the valve and 5 samples of delay (the 50 Hz spool
# loop's lag), so its sampling limit is g·dt 0.321. The earlier units (x1, x2 in cm, P_l in
# 3 MPa) put it at g·dt 0.29, 0.90 of that limit. The harness's adversarial plant (D × 1.3,
# V × 0.7, β_e × 1.3, C_d × 1.3, spool bandwidth × 0.87) raises the pressure gain per spool
# opening 1.9× (β_e/V; 2.4× with C_d), and its slower spool lowers the limit to 0.278
# (6 samples). The valve then oscillated at the spool loop's 43 Hz from rest on: 86 switches
# between ±10 V, at a limit 27 %, RMS 4.1× nominal. A coarser P_l alone does not cure it:
# with x2 in cm the product of the speed and pressure bandwidths, ½k·α2·s2 · ½k·α3, does not
# depend on the pressure unit. A pressure layer slow enough puts the speed layer above it,
# and u1 limit-cycles instead (measured at 5, 6.25, 8.3, 10 and 12.5 MPa units: the valve
# made 61, 51, 31, 41 and 0 switches, u1 0, 0, 0, 47 and 74).
# Now: P_l in advise's 7.14 MPa, g·dt 0.122. A gain × 1.9 stays inside the limit (0.232 <
# 0.321, and < 0.278 at 6 samples); × 2.4 reaches 0.294. x1 and x2 are in 2.5 cm at the
# ground, which puts the speed layer at ½k·α·s = 53 1/s, 2.3× below the pressure layer's
# 122 1/s and 35× above the position layer. The linearised loop holds x3's α × [0.1, 2.37]
# and x2's × [0.1, 4.1]. Advise's own spacing rule (≥ 3) is not met here; its x1, x2 of
# 5 cm met it but tracked at 0.95 cm/s, 1.8× hda_wheel_motor (its next 1-2-5 step, 2 cm,
# spaces the layers only 1.85×). u1 may ask ±59 MPa, as in hda_wheel_motor: ½k·8.26 =
# 12.4 V covers the valve from zero load pressure. The advised ±2.52 (the earlier ±18 MPa
# converted) opened the valve at most 3.8 V, and u0 and u1 then sat at their limits 43 %
# and 52 % of the nominal run.
# Full program (`grc-hil sim hda_wheel_motor_spool --json`, in 2.5 cm/s): RMS 0.220 and max
# 1.25, i.e. 0.55 and 3.1 cm/s (hda_wheel_motor: 0.54, 3.1 cm/s). Robustness harness
# (32 plants, search, variations): passes. It passes 32/32 plants and every variation;
# its worst case is the adversarial plant (every factor at a bound: D, β_e, C_d and the
# spool bandwidth × 0.7, V and the rest × 1.3, load × 1.5), RMS 2.4× and max 2.5× nominal.
# The earlier adversarial plant tracks at 0.89× nominal, with no valve switch.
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
  x1: {name: s_ground, unit: 2.5 cm, signal: position, scale: 1.920904}   # 100·0.85/17.7 / 2.5
  x2: {name: v_ground, unit: 2.5 cm/s, signal: velocity, scale: 1.920904}
  x3: {name: P_l, unit: 7.14 MPa, signal: {difference: [p_a, p_b]}, scale: 1.4e-7}
controls:
  u0: {unit: 2.5 cm/s, u_min: -20.0, u_max: 20.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01}   # ±50 cm/s
  u1: {unit: 7.14 MPa, u_min: -8.26, u_max: 8.26, k: 3, eps: 1, gamma: 0.001, delta: 0.01}   # ±59 MPa
  u2: {unit: V, u_min: -10.0, u_max: 10.0, k: 3, eps: 1, gamma: 0.001, delta: 0.01,
       command: valve, safe: 0.0}
reference:
  # A joystick-like ground-speed program (in 2.5 cm/s: the cm/s figures / 2.5): pushes, holds, a reversal through zero,
  # a fast stop, creeping and a second reversal; ramps are lever movements (0.3–2 s).
  # `grc-hil sim hda_wheel_motor --joystick tests/data/joystick/exp2_session.jsonl`
  # replays a recorded human session instead.
  kind: velocity
  error_state: x2
  limits: {v_max: 60.0, a_max: 40.0}     # 150 cm/s, 100 cm/s²
  points:
    - [0.0, 0.0]
    - [1.0, 0.0]
    - [1.5, 20.0]
    - [8.0, 20.0]
    - [10.0, 48.0]
    - [18.0, 48.0]
    - [19.0, 24.0]
    - [24.0, 24.0]
    - [26.0, -24.0]
    - [33.0, -24.0]
    - [33.4, 0.0]
    - [36.0, 0.0]
    - [36.3, 12.0]
    - [42.0, 12.0]
    - [44.0, 40.0]
    - [50.0, 40.0]
    - [51.5, -16.0]
    - [57.0, -16.0]
    - [58.0, 4.0]
    - [62.0, 4.0]
    - [63.0, 0.0]
    - [65.0, 0.0]
plant:                       # emulator only: the controller never reads this section
  preset: hda_wheel_motor    # grc_hil/plants/presets/hda_wheel_motor.yaml, sources inside
  step_s: 2.0e-4             # 5 kHz: the valve electronics update every sub-step
  params: {spool_loop: true, spool_bandwidth_hz: 50.0, spool_damping: 0.7071,
           spool_mass: 0.05, spool_force_max: 20.0}
