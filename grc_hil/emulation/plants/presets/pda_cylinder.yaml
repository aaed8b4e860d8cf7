# Pneumatic cylinder with a proportional 5/3 valve, no valve dynamics (eqs. 15-16).
# Source: PLANT_PARAMETERS.md "Pneumatic cylinder": R 287, T 293 K, k 1.4, P_s 6-7 bar abs,
# p_atm 1.013e+5, critical ratio 0.528, C_d 0.8, bore 25-40 mm, stroke 0.1-0.5 m, dead volume
# 1e-6..5e-5 m³, payload 1-10 kg, viscous 20-100 N·s/m, Coulomb 10-40 N.
# Valve: 0..10 V centred at 5 V (MPYE type); area_max 1e-5 m² gives a choked flow of
# 0.8·1e-5·2.36e-3·7e+5 = 0.013 kg/s ≈ 660 NL/min, the size of an MPYE-5-1/8 HF.
# Sanity: A1 = 8.04e-4 m², A2 = 6.91e-4 m²; push capacity (P_s − p_atm) A1 = 481 N,
# pull (P_s − p_atm) A2 = 414 N, against the 20 N load and 20 N Coulomb friction.
# Pneumatic natural frequency √(k (A1² P1/V1 + A2² P2/V2)/m) ≈ 63 rad/s (10 Hz) at
# mid-stroke and 4 bar, ≤ 182 rad/s at the stroke ends → h·ω ≤ 0.046 at 0.25 ms.
plant:
  model: pneumatic_cylinder
  step_s: 2.5e-4
  params:
    bore: 0.032             # m, within 25-40 mm
    rod: 0.012              # m, ISO 15552 rod for a 32 mm bore
    stroke: 0.2             # m, within 0.1-0.5 m
    V_d1: 1.0e-5            # m³, ports + tube, within 1e-6..5e-5
    V_d2: 1.0e-5            # m³
    P_s: 7.0e+5              # Pa absolute, 6-7 bar abs
    p_atm: 101325.0         # Pa
    kappa: 1.4              # -, adiabatic (K_p of eq. 15)
    R: 287.0                # J/(kg·K)
    T: 293.15               # K
    flow_model: iso6358     # sonic/subsonic orifice with b = 0.528 (eq. 16 is available as eq16)
    C_d: 0.8                # -
    area_max: 1.0e-5        # m², MPYE-5-1/8 HF class
    b_crit: 0.528           # - critical pressure ratio
    u_center: 5.0           # V, valve neutral
    u_span: 5.0             # V, neutral → full opening
    u_min: 0.0              # V
    u_max: 10.0             # V
    m: 2.0                  # kg, payload + piston, within 1-10 kg
    b: 50.0                 # N·s/m, within 20-100
    F_c: 20.0               # N, within 10-40
    v_s: 1.0e-3             # m/s
  load:
    - {kind: constant, value: 20.0}    # N against +x (spring return / process force)
  supply: {kind: sine, amplitude_frac: 0.02, freq_hz: 0.2, noise_frac: 0.002}  # compressor cycling
  sensors:
    position: {noise_std: 2.0e-5, quantum: 5.0e-6}   # m, potentiometer, 16 bit over 0.2 m
    velocity: {noise_std: 2.0e-3, quantum: 0.0}      # m/s
    acceleration: {noise_std: 0.05, quantum: 0.0}    # m/s², accelerometer
    p_a: {noise_std: 500.0, quantum: 250.0}          # Pa, 0.05 % of 10 bar
    p_b: {noise_std: 500.0, quantum: 250.0}
