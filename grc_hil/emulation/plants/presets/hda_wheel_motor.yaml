# Valve-controlled hydraulic motor driving a wheel of the 5.5 t robot: Experiment 2 (eqs. 11-14).
# Sources: PLANT_PARAMETERS.md "Hydraulic motor with spool dynamics" (the public set:
# V 1.35e-4 m³, β_e 2.8e+8 Pa, P_s 20 MPa, P_r 0.5 MPa, C_t 7e-12; typical W, τ_v, x_v max,
# C_d) and "The two experiments": wheel radius 0.85 m, gear ratio 17.7, 5.5 t vehicle,
# Danfoss OMSS-class motor.
# Displacement: the public set's D_m 2e-4 m³/rad (1.26 L/rev) would need 500 L/min at
# 2 m/s and give 70 kN·m at the wheel: far too large for this vehicle. An OMS/OMSS-class
# orbital motor of 80 cm³/rev is used instead: D = 80e-6/(2π) = 1.273e-5 m³/rad.
# Assumptions: 4 driven wheels share the vehicle mass equally, no slip, rigid drivetrain.
#   J_eq = J + m r²/(4 N²) = 0.05 + 1375·0.85²/17.7² = 3.22 kg·m² at the motor
#   rolling resistance c_rr m g r/(4 N) = 0.03·1375·9.81·0.85/17.7 = 19.4 N·m at the motor
# Sanity: torque capacity D (P_s − P_r) = 248 N·m at the motor (4.4 kN traction per wheel)
# against 19.4 + 5 N·m of resistance and the 32 N·m of a 5 % grade; no-load top speed
# C_d W x_v,max √((P_s−P_r)/ρ)/D = 90 rad/s at the motor = 5.1 rad/s at the wheel
# (4.3 m/s); hydraulic mode ω_h = √(2 β D²/(V J_eq)) = 14.4 rad/s (2.3 Hz: the hose
# compliance against the vehicle mass), heavily damped by the leakage C_t.
plant:
  model: hydraulic_motor
  step_s: 2.5e-4
  params:
    D: 1.273e-5             # m³/rad, 80 cm³/rev orbital motor (OMS class, see above)
    V: 1.35e-4              # m³, public set (motor side + hose)
    beta_e: 2.8e+8           # Pa, public set (effective, with hoses)
    P_s: 20.0e+6             # Pa, public set
    P_r: 0.5e+6              # Pa, public set
    C_d: 0.61               # -, PLANT_PARAMETERS.md
    rho: 860.0              # kg/m³, mineral oil (850-870)
    W: 0.025                # m, π·8 mm spool, within 0.02-0.03 (PLANT_PARAMETERS.md)
    tau_v: 3.0e-3           # s, within 1-5 ms (PLANT_PARAMETERS.md)
    K_v: 1.25e-6            # m²/V: 10 V → x_v = K_v·u/W = 0.5 mm (full travel)
    x_v_max: 5.0e-4         # m, within 0.5-1 mm (PLANT_PARAMETERS.md)
    u_max: 10.0             # V, ±10 V valve input
    C_t: 7.0e-12            # m³/(s·Pa), public set (orbital motors leak)
    J: 0.05                 # kg·m², assumed motor + gear input inertia (0.01-0.5 range)
    b: 0.2                  # N·m·s/rad, within 0.01-1 (PLANT_PARAMETERS.md)
    tau_c: 5.0              # N·m, assumed orbital-motor mechanical loss torque
    omega_s: 0.05           # rad/s, Coulomb smoothing
    gear_ratio: 17.7        # -, Experiment 2
    wheel_radius: 0.85      # m, Experiment 2
    vehicle_mass: 5500.0    # kg, Experiment 2
    driven_wheels: 4        # assumption: 4 driven wheels share the mass
    rolling_coeff: 0.03     # -, assumed firm off-road ground
    p_relief: 22.0e+6        # Pa, 1.1·P_s
  load:
    - {kind: step, t: 10.0, value: 32.4}          # N·m at the motor: a 5 % grade from t = 10 s
    - {kind: sine, amplitude: 5.0, freq_hz: 0.3}  # N·m, terrain unevenness
  supply: {kind: sine, amplitude_frac: 0.03, freq_hz: 0.5, noise_frac: 0.005}
  sensors:
    position: {noise_std: 0.0, quantum: 6.136e-3}    # rad, 1024-count motor encoder
    velocity: {noise_std: 0.05, quantum: 0.0}        # rad/s at the motor
    wheel_velocity: {noise_std: 3.0e-3, quantum: 0.0}
    p_a: {noise_std: 5.0e+4, quantum: 1.0e+4}          # Pa
    p_b: {noise_std: 5.0e+4, quantum: 1.0e+4}
    p_s: {noise_std: 5.0e+4, quantum: 1.0e+4}
    spool: {noise_std: 1.0e-6, quantum: 0.0}         # m, LVDT
