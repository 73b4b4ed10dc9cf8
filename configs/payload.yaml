# A payload of 1 kg is added at 4 s: the estimator should follow the new mass.
duration_s: 12.0
motor:
  payload_change: {at_s: 4.0, mass: 3.75}
trajectory:
  cycles: 7
