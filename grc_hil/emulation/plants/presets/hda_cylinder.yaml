# Valve-controlled double-rod hydraulic cylinder, no valve dynamics (eqs. 7-10).
# Source: PLANT_PARAMETERS.md "Hydraulic cylinder, heavy-duty set" (Merritt, Jelali & Kroll):
# P_s 20 MPa, P_r 0.1-0.5 MPa, bore 80 / rod 50 mm, β_e 0.7-1.2 GPa, C_t 1e-13..1e-12,
# b 1e+3..1e+4 N·s/m, valve gain from rated flow at Δp_N = 3.5 MPa per land.
# Double rod 80/50: both sides have the annulus A = π/4 (0.08² − 0.05²) = 3.06e-3 m².
# Sanity: force capacity A (P_s − P_r) = 60 kN against the 20 kN (+5 kN) load → P_l = 6.5 MPa
# to hold it; speed at full valve under that load ≈ q_rated·√(6.6/3.5)/A = 0.45 m/s.
# Hydraulic natural frequency ω_h = √(β A² (1/V1 + 1/V2)/m): 197 rad/s (31 Hz) at
# mid-stroke, 336 rad/s at the stroke end (V_min 0.2 L) → h·ω ≤ 0.084 at the 0.25 ms step.
# Valve pressure-flow time constant V0/(β K_c) ≈ 7 ms at full opening, well under 1 ms
# near ΔP → 0 (the orifice root's slope) → linearly implicit pressure update.
plant:
  model: hydraulic_cylinder
  step_s: 2.5e-4
  params:
    A: 3.06e-3              # m², annulus of 80/50 mm (PLANT_PARAMETERS.md: A2)
    stroke: 0.5             # m, assumed heavy-duty stroke
    V0: 9.65e-4             # m³, A·stroke/2 = 7.65e-4 + 2e-4 hoses/valve block (assumed)
    beta_e: 1.0e+9           # Pa, mid of 0.7-1.2 GPa (PLANT_PARAMETERS.md)
    P_s: 20.0e+6             # Pa (PLANT_PARAMETERS.md)
    P_r: 0.3e+6              # Pa, mid of 0.1-0.5 MPa (PLANT_PARAMETERS.md)
    q_rated: 1.0e-3         # m³/s = 60 L/min at 10 V and 3.5 MPa per land (assumed servo valve size)
    dp_rated: 3.5e+6         # Pa per land (PLANT_PARAMETERS.md)
    u_max: 10.0             # V, ±10 V valve input
    C_t: 5.0e-13            # m³/(s·Pa), mid of 1e-13..1e-12 (PLANT_PARAMETERS.md)
    m: 500.0                # kg, assumed moving mass (piston, rod, load)
    b: 5000.0               # N·s/m, within 1e+3..1e+4 (PLANT_PARAMETERS.md)
    F_c: 500.0              # N, assumed seal friction (0.8 % of capacity)
    v_s: 1.0e-3             # m/s, Coulomb smoothing
    dp_lam: 1.0e+4           # Pa, laminar region of the orifice root
    p_min: 1.0e+4            # Pa, cavitation floor
    p_relief: 22.0e+6        # Pa, chamber relief valves at 1.1·P_s
  load:
    - {kind: constant, value: 20000.0}                 # N against +x (a lifted load)
    - {kind: sine, amplitude: 5000.0, freq_hz: 1.0}    # N, process disturbance
  initial:
    p_a: 13.42e+6            # Pa: (P_s+P_r)/2 + P_l/2 with P_l = 20 kN / A = 6.54 MPa (at rest)
    p_b: 6.88e+6             # Pa: (P_s+P_r)/2 − P_l/2
  supply: {kind: sine, amplitude_frac: 0.03, freq_hz: 0.5, noise_frac: 0.005}   # pump compensator
  sensors:
    position: {noise_std: 5.0e-6, quantum: 1.0e-6}     # m, magnetostrictive transducer
    velocity: {noise_std: 1.0e-3, quantum: 0.0}        # m/s
    p_a: {noise_std: 2.5e+4, quantum: 6.1e+3}            # Pa, 0.1 % of 25 MPa, 12 bit
    p_b: {noise_std: 2.5e+4, quantum: 6.1e+3}
    p_s: {noise_std: 2.5e+4, quantum: 6.1e+3}
