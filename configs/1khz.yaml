# A 1 ms cycle, as many CANopen drives run. The loop lag (one-cycle command delay, hold,
# velocity difference) doubles against 2 kHz, so the feedback gains are halved and the
# fast-adaptation rates quartered; the defaults limit-cycle at this rate.
rate_hz: 1000
controller:
  k1: 150.0
  k2: 500.0
  ks2: 250.0
  gamma_d: 62500.0
  darc_gamma: [100.0, 1000.0, 1000.0, 62500.0]
