# An XY stage: two axes, X and Y, DIARC on both, following a 50 mm circle at 0.2 m/s.
# Run: motor-twin run configs/xy.yaml --in-process (docs/axes.md)
# Every top-level section is shared; each axes entry's keys are merged over it.
rate_hz: 1000            # 1 kHz: two axes fit a 1 Mbit/s classic CAN bus there
seed: 1

controller:              # the 1 kHz gains of configs/1khz.yaml (the 2 kHz defaults ring at 1 kHz)
  kind: diarc
  k1: 150.0
  k2: 500.0
  ks2: 250.0
  gamma_d: 62500.0
  darc_gamma: [100.0, 1000.0, 1000.0, 62500.0]

axes:
  - name: x
    drive: {node_id: 1}
  - name: y
    drive: {node_id: 2}
    motor: {mass: 3.25}  # Y carries X: a heavier moving part

path:                    # both axes follow it: X its x, Y its y
  axes: [x, y]
  kind: circle
  center_m: [0.0, 0.05]  # the start point (angle -90 deg) is (0, 0), where the axes stand
  radius_m: 0.05
  start_angle_deg: -90
  speed_m_s: 0.2
  revolutions: 1
  ramp_s: 0.2            # smooth start and stop: 1.9 m/s^2 at most along the path
