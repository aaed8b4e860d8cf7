# Pneumatic cylinder with a first-order spool in front: PDA with valve dynamics
# (Table 1: x4 = W·x_v; eqs. 11, 15-16). Same cylinder as pda_cylinder.yaml.
# Sources: PLANT_PARAMETERS.md "Pneumatic cylinder"; spool lag of the eq. 11 form.
# Spool: τ_v = 3 ms (≈ 50 Hz bandwidth, proportional valve class; PLANT_PARAMETERS.md gives
# 1-5 ms for servo-valve spools), travel ±1 mm (assumed) at ±5 V from the 5 V neutral.
# Sanity: as pda_cylinder (481 N push capacity vs 20 N load, 63 rad/s pneumatic mode); the
# spool pole 1/τ_v = 333 rad/s sits well above the 63 rad/s mode.
plant:
  model: pneumatic_cylinder_valve
  step_s: 2.5e-4
  params:
    bore: 0.032
    rod: 0.012
    stroke: 0.2
    V_d1: 1.0e-5
    V_d2: 1.0e-5
    P_s: 7.0e+5
    p_atm: 101325.0
    kappa: 1.4
    R: 287.0
    T: 293.15
    flow_model: iso6358
    C_d: 0.8
    area_max: 1.0e-5
    b_crit: 0.528
    u_center: 5.0
    u_span: 5.0
    u_min: 0.0
    u_max: 10.0
    m: 2.0
    b: 50.0
    F_c: 20.0
    v_s: 1.0e-3
    valve_tau: 3.0e-3       # s, spool time constant (see header)
    x_v_max: 1.0e-3         # m, spool travel at full opening (assumed)
    K_v: 2.0e-4             # m/V = x_v_max / u_span
  load:
    - {kind: constant, value: 20.0}
  supply: {kind: sine, amplitude_frac: 0.02, freq_hz: 0.2, noise_frac: 0.002}
  sensors:
    position: {noise_std: 2.0e-5, quantum: 5.0e-6}
    velocity: {noise_std: 2.0e-3, quantum: 0.0}
    acceleration: {noise_std: 0.05, quantum: 0.0}
    p_a: {noise_std: 500.0, quantum: 250.0}
    p_b: {noise_std: 500.0, quantum: 250.0}
    spool: {noise_std: 2.0e-6, quantum: 0.0}         # m, spool LVDT
