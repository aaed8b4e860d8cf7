# Universal (series-wound) motor EDA, rotary load through a gearbox (eqs. 1-2).
# Source: PLANT_PARAMETERS.md "Universal / DC motor": the Heinzmann PMG-132 set
# (R_a 16 mΩ, L_a 19 µH, k_t 0.165 Wb at nominal 97 A, J 0.025 kg·m², 60 V) re-wound as a
# series motor: the flux follows the current and saturates, as that section asks.
# Sanity: electrical time constant L/R = 79 µH / 26 mΩ = 3.0 ms; electromechanical mode
# φ/√(L·J_eq) ≈ 0.165/√(79e-6·0.030) ≈ 107 rad/s (17 Hz); torque at 97 A ≈ 16 N·m at the
# motor → 152 N·m at the load (N 10, η 0.95) against the 50 N·m load (33 % of nominal);
# speed at 60 V carrying the load ≈ 56 rad/s at the load shaft.
plant:
  model: universal_motor
  step_s: 2.5e-4            # 4 sub-steps per 1 ms period; h·ω_em = 0.03
  params:
    R_a: 0.016              # Ω, PMG-132 armature (PLANT_PARAMETERS.md)
    R_f: 0.010              # Ω, series field: assumed ~60 % of R_a (low-voltage series field)
    L_a: 1.9e-5             # H, PMG-132 armature (PLANT_PARAMETERS.md)
    L_f: 6.0e-5             # H, series field: assumed 3×L_a (field windings carry the flux)
    k_phi: 2.21e-3          # Wb/A, chosen so φ(97 A) = 0.165 Wb = PMG-132 k_t with phi_sat below
    phi_sat: 0.22           # Wb, assumed saturation 1.33× the nominal flux
    field_rectified: true   # field in a diode bridge: torque reverses with V (bidirectional EDA)
    J_m: 0.025              # kg·m², PMG-132 rotor (PLANT_PARAMETERS.md)
    b_m: 1.0e-3             # N·m·s/rad, assumed bearing/brush drag (0.35 N·m at 350 rad/s)
    tau_fs: 0.1             # N·m, assumed brush friction τ_fs (0.6 % of nominal torque)
    omega_s: 1.0            # rad/s, Coulomb smoothing
    gear_ratio: 10.0        # -, assumed gearbox (PLANT_PARAMETERS.md gives none for this motor)
    efficiency: 0.95        # -, single-stage planetary, typical
    J_load: 0.5             # kg·m², load arm at the output (reflects to 0.0053 kg·m² at the motor)
    b_load: 0.5             # N·m·s/rad, load bearing damping
    V_max: 60.0             # V, PMG-132 nominal voltage = chopper limit
  load:
    - {kind: constant, value: 50.0}                    # N·m at the load shaft, 33 % of capacity
    - {kind: sine, amplitude: 10.0, freq_hz: 0.5, phase: 0.0}   # N·m, cyclic process load
  supply: {kind: sine, amplitude_frac: 0.02, freq_hz: 1.0, noise_frac: 0.002}   # battery sag/ripple
  sensors:
    position: {noise_std: 0.0, quantum: 1.5e-4}        # rad, 1024-line encoder ×4 on the motor, /N
    velocity: {noise_std: 0.01, quantum: 0.0}          # rad/s, differentiated encoder
    current: {noise_std: 0.2, quantum: 0.05}           # A, hall sensor, 12-bit over ±100 A
