# The paper's second comparison: force ripple plus a step disturbance (0.3 V = 15 N at 4.3 s).
motor:
  ripple: {amplitude: 2.5, period: 0.06}
  disturbances:
    - {kind: step, at_s: 4.3, value: 15.0}
