# Linear motor with electrical dynamics (n = 3): voltage input, L di/dt = u - R i - Ke v,
# force Kf i. DIARC/IARC/DARC come from the general design (README: "Other systems").
# Try: motor-twin compare configs/electrical.yaml
motor:
  model: electrical
  inductance: 0.004        # H
  resistance: 4.0          # Ohm
  back_emf: 50.0           # V*s/m
  force_constant: 50.0     # N/A (known to the controller)
  voltage_limit: 300.0     # V
  current_resolution: 0.001  # A, current sensor step
controller:
  k3: 2.0                  # V/A, current-error feedback (k_3s1)
  ks3: 1.0                 # V/A, robust gain k_3s2
  gamma_d3: 3000.0         # fast adaptation rate of dc_hat_3
  dc3_max: 20.0            # V
  bounds:
    inductance: [0.002, 0.008]
    resistance: [2.0, 8.0]
    back_emf: [25.0, 75.0]
  initial: {inductance: 0.003, resistance: 3.0, back_emf: 40.0}
