# A gantry: X on a beam carried by two parallel motors Y1 and Y2. Y2 carries 20 % more mass,
# a racking force twists the beam, and the synchronising term holds the skew y1 - y2.
# Run: motor-twin run configs/gantry.yaml --in-process (docs/axes.md);
# --set gantry.sync=none shows the skew without it.
rate_hz: 1000
seed: 1

bus:                     # three nodes at 1 kHz load classical CAN to 87 % at worst-case bit
  fd: true               # stuffing, over the 80 % left for them: the PDOs go in CAN FD frames
  data_bitrate: 2000000  # (docs/axes.md; a vcan needs mtu 72)

controller:              # the 1 kHz gains of configs/1khz.yaml (the 2 kHz defaults ring at 1 kHz)
  kind: diarc
  k1: 150.0
  k2: 500.0
  ks2: 250.0
  gamma_d: 62500.0
  darc_gamma: [100.0, 1000.0, 1000.0, 62500.0]

trajectory:              # X's move; Y1's below, which Y2 shares
  kind: point_to_point
  distance: 0.2
  v_max: 0.5
  a_max: 5.0
  j_max: 500.0
  dwell_s: 0.2
  cycles: 2

axes:
  - name: x
    drive: {node_id: 1}
  - name: y1
    drive: {node_id: 2}
    trajectory: {kind: sine, amplitude: 0.05, frequency_hz: 1.0}
  - name: y2
    drive: {node_id: 3}
    motor: {mass: 3.3}   # +20 % of 2.75 kg

duration_s: 3.0

gantry:
  axes: [y1, y2]
  sync: cross_coupling   # cross_coupling | mean_difference | none
  sync_kp_N_per_m: 1.0e5   # N/m; with kd, the difference mode stays within the 1 kHz lag limit
  sync_kd_N_s_per_m: 100.0
  beam_stiffness_N_per_m: 2.0e4
  beam_damping_N_s_per_m: 20.0
  racking: {kind: sine, amplitude: 40.0, frequency_hz: 7.0}
