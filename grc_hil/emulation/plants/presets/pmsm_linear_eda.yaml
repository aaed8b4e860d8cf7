# PMSM linear EDA through a 5:1 gear and a 10 mm ball screw: Experiment 1 (73 kN load).
# Source: PLANT_PARAMETERS.md "PMSM": gym-electric-motor defaults (Brosch et al. 2020):
# n_p 3, R_s 18 mΩ, L_d 0.37 mH, L_q 1.2 mH, ψ 66 mWb, J 0.03883 kg·m², 300 V, 400 A, 4000 rpm.
# Force capacity: r = lead/(2π N) = 0.01/(2π·5) = 3.183e-4 m/rad; 73 kN needs
# τ = F r / η = 73000·3.183e-4/0.9 = 25.8 N·m = 87 A of i_q (k_t = 1.5·3·0.066 = 0.297 N·m/A);
# the nominal 240 A gives 71 N·m → 202 kN, the 400 A limit 336 kN. Reflected rotor inertia
# J_m/r² = 3.83e+5 kg dominates the 7.4 t load mass: at 240 A the spare force accelerates
# ≈ 0.33 m/s². Top speed at 4000 rpm = 419 rad/s → 0.133 m/s. Electrical time constants
# L_d/R = 21 ms, L_q/R = 67 ms; electromechanical mode √(k_t n_p ψ/(L_q J_m)) ≈ 35 rad/s.
plant:
  model: pmsm
  step_s: 2.5e-4            # Crank–Nicolson on i_d,i_q: n_p ω h ≤ 0.31 at 4000 rpm
  params:
    n_p: 3                  # pole pairs (gym-electric-motor)
    R_s: 0.018              # Ω (gym-electric-motor)
    L_d: 3.7e-4             # H (gym-electric-motor)
    L_q: 1.2e-3             # H (gym-electric-motor)
    psi: 0.066              # Wb (gym-electric-motor)
    dR_s: 0.0036            # Ω, ΔR_s: +20 % hot stator (eq. 3 uncertainty)
    dL_d: 0.0               # H, ΔL_d
    dL_q: -6.0e-5           # H, ΔL_q: −5 % q-axis saturation at load current
    dpsi: -0.002            # Wb, Δφ_m: −3 % warm magnets
    J_m: 0.03883            # kg·m², rotor (gym-electric-motor)
    b_m: 1.0e-3             # N·m·s/rad, assumed bearings (reflects to 9.9e+3 N·s/m)
    transmission: ball_screw
    gear_ratio: 5.0         # PLANT_PARAMETERS.md ball-screw sizing: 5:1 gear
    lead: 0.01              # m/rev, PLANT_PARAMETERS.md ball-screw sizing
    efficiency: 0.9         # PLANT_PARAMETERS.md ball-screw sizing
    J_load: 7440.0          # kg, assumed lifted mass whose weight is the 73 kN load (73e+3/9.81)
    b_load: 2000.0          # N·s/m, assumed guide and seal damping
    k_eq: 0.0               # N/m, rigid mounting (eq. 6 spring term off)
    f_eq: 1.0               # -, load enters as is (eq. 6)
    F_c: 500.0              # N, assumed ball-screw + guide Coulomb friction (0.7 % of the load)
    v_s: 1.0e-3             # m/s, Coulomb smoothing
    u_dc: 300.0             # V, gym-electric-motor voltage limit as DC link → |u_dq| ≤ 173 V
  load:
    - {kind: constant, value: 73000.0}   # N against +x: the Experiment 1 load
  supply: {kind: sine, amplitude_frac: 0.02, freq_hz: 100.0, noise_frac: 0.002}  # DC-link ripple
  sensors:
    position: {noise_std: 0.0, quantum: 1.0e-6}      # m, 1 µm drive-reported position
    velocity: {noise_std: 1.0e-4, quantum: 0.0}      # m/s
    i_a: {noise_std: 0.5, quantum: 0.1}              # A, phase current sensors
    i_b: {noise_std: 0.5, quantum: 0.1}
    i_c: {noise_std: 0.5, quantum: 0.1}
    i_d: {noise_std: 0.3, quantum: 0.0}              # A, drive-reported d-q currents
    i_q: {noise_std: 0.3, quantum: 0.0}
    theta_e: {noise_std: 0.0, quantum: 1.534e-3}     # rad, 12-bit electrical angle
