# Sinusoidal tracking: friction reversals dominate.
duration_s: 8.0
trajectory:
  kind: sine
  amplitude: 0.1         # m
  frequency_hz: 1.0
