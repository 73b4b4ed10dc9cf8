# The default drive session: what `motor-twin run` does with no file. SI units.
# Copy this file and edit; `motor-twin check FILE` prints every resolved value.
rate_hz: 2000            # control and SYNC rate, Hz
seed: 1
# duration_s: 9.0        # default: the trajectory's own length

motor:                   # true parameters of the twin (for a real drive: the nominal model)
  mass: 2.75             # kg
  viscous: 11.25         # N*s/m
  coulomb: 6.25          # N
  offset: 5.0            # N, constant force dn
  force_limit: 500.0     # N
  friction_shape: tanh   # Sf(v) = tanh(v / friction_velocity)
  friction_velocity: 0.001
  friction_model: smooth # plant only: smooth (the model above) | stiction (sticks at rest, Karnopp)
  static_friction: 9.0   # N, stiction: breakaway force (>= coulomb)
  stribeck_velocity: 0.01  # m/s, stiction: exp(-(v/vs)^2) from static_friction down to coulomb
  ripple: {amplitude: 0.0, period: 0.06}   # N, m
  disturbances: []       # e.g. [{kind: step, at_s: 4.3, value: 15}]
  substeps: 2            # RK4 steps per control sample (5 nm from a tight solve_ivp)

encoder:
  resolution: 1.0e-6     # m per increment

controller:
  kind: diarc            # diarc | iarc | darc | pid
  k1: 300.0              # 1/s
  k2: 1000.0             # N*s/m  (k_s1)
  ks2: 500.0             # N*s/m  (k_s2, robust)
  gamma_d: 250000.0      # fast adaptation rate of dc_hat
  dc_max: 50.0           # N, bound of dc_hat
  bounds:                # Assumption 1
    mass: [1.25, 4.25]
    viscous: [5.0, 17.5]
    coulomb: [2.5, 10.0]
    offset: [-50.0, 50.0]
  initial: {mass: 2.0, viscous: 8.0, coulomb: 4.0, offset: 0.0}
  estimator:
    kind: least_squares  # least_squares | gradient
    filter_hz: 20.0
    forgetting: 1.0
    rho0: 100.0
    rho1: 0.001
    rho_max: 10000.0
    rate_limit: 1000.0
    min_speed: 0.02

trajectory:
  kind: point_to_point   # point_to_point | sine | multisine | csv
  distance: 0.4          # m
  v_max: 1.0             # m/s
  a_max: 12.0            # m/s^2
  j_max: 1200.0          # m/s^3
  dwell_s: 0.4
  cycles: 5
