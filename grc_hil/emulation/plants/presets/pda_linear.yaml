# Linearised third-order pneumatic servo (eq. 17), matched to pda_cylinder.yaml.
# Source: eq. 17 (Ren et al. 2019); the coefficients are not published there, so they are
# read off the nonlinear pda_cylinder preset at mid-stroke: steady speed ≈ 0.5 m/s per volt
# away from the 5 V neutral, pneumatic mode ω_n ≈ 63 rad/s (10 Hz) with ζ ≈ 0.3.
#   a2 = −ω_n² = −4000 1/s², a3 = −2 ζ ω_n = −38 1/s, b = 0.5 m/s/V · ω_n² = 2000 m/(s³·V),
#   a1 = 0 (no position stiffness at mid-stroke), Δu = −5 V (0..10 V valve centred at 5 V).
plant:
  model: pneumatic_linear
  step_s: 1.0e-3            # exact ZOH discretisation: any step is exact for constant inputs
  params:
    a1: 0.0
    a2: -4000.0
    a3: -38.0
    b: 2000.0
    delta_u: -5.0
    d: 0.0
    u_min: 0.0
    u_max: 10.0
  sensors:
    position: {noise_std: 2.0e-5, quantum: 5.0e-6}
    velocity: {noise_std: 2.0e-3, quantum: 0.0}
    acceleration: {noise_std: 0.05, quantum: 0.0}
