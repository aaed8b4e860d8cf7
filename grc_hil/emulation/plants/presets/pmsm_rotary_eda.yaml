# PMSM rotary EDA through a 10:1 gearbox (eqs. 3-5, 6').
# Source: PLANT_PARAMETERS.md "PMSM", the alternative set: ψ 0.1064 Wb, L_d 0.52 mH,
# L_q 1.26 mH, R_s 115 mΩ, 4 pole pairs, J 0.01 kg·m², B 0.005 N·m·s/rad.
# Sanity: k_t = 1.5·4·0.1064 = 0.638 N·m/A; the 100 N·m load needs 100/(10·0.95·0.638)
# = 16.5 A; 60 A give 364 N·m at the load. Load-side inertia J_load + J_m N² = 2 + 1 = 3 kg·m².
# Electrical time constants L_d/R = 4.5 ms, L_q/R = 11 ms; electromechanical mode
# √(k_t n_p ψ/(L_q J_m)) ≈ 147 rad/s (23 Hz). Back-EMF limit at u_dc/√3 = 173 V:
# ω_e ψ = 173 → ω_m ≈ 407 rad/s (3900 rpm).
plant:
  model: pmsm
  step_s: 2.5e-4
  params:
    n_p: 4                  # pole pairs (alternative set)
    R_s: 0.115              # Ω (alternative set)
    L_d: 5.2e-4             # H (alternative set)
    L_q: 1.26e-3            # H (alternative set)
    psi: 0.1064             # Wb (alternative set)
    dR_s: 0.0115            # Ω, ΔR_s: +10 % hot stator
    dL_d: 0.0               # H
    dL_q: -6.3e-5           # H, −5 % saturation
    dpsi: -0.0032           # Wb, −3 % warm magnets
    J_m: 0.01               # kg·m² (alternative set)
    b_m: 0.005              # N·m·s/rad (alternative set, B)
    transmission: gearbox
    gear_ratio: 10.0        # -, assumed planetary gearbox
    efficiency: 0.95        # -, typical
    J_load: 2.0             # kg·m², assumed swing arm
    b_load: 0.5             # N·m·s/rad, assumed output bearing damping
    k_eq: 0.0               # N·m/rad, no spring
    f_eq: 1.0
    F_c: 2.0                # N·m, assumed output Coulomb friction
    v_s: 1.0e-2             # rad/s
    u_dc: 300.0             # V, DC link (same inverter as the linear set)
  load:
    - {kind: constant, value: 100.0}                       # N·m against +θ (gravity-like)
    - {kind: sine, amplitude: 20.0, freq_hz: 0.5}          # N·m process disturbance
  supply: {kind: sine, amplitude_frac: 0.02, freq_hz: 100.0, noise_frac: 0.002}
  sensors:
    position: {noise_std: 0.0, quantum: 1.0e-5}      # rad, 19-bit encoder on the motor / N
    velocity: {noise_std: 1.0e-3, quantum: 0.0}      # rad/s
    i_a: {noise_std: 0.1, quantum: 0.02}
    i_b: {noise_std: 0.1, quantum: 0.02}
    i_c: {noise_std: 0.1, quantum: 0.02}
    i_d: {noise_std: 0.05, quantum: 0.0}
    i_q: {noise_std: 0.05, quantum: 0.0}
    theta_e: {noise_std: 0.0, quantum: 1.534e-3}
