# DIARC's feedback gains over a light-to-heavy mover, with ripple and a 15 N step
# (configs/disturbed.yaml): 50 samples of the mass x 4 x 3 x 3 gain grid = 1800 runs.
base: ../disturbed.yaml
samples: 50
seed: 2
axes:
  motor.mass: {uniform: [1.25, 4.25]}
  controller.k1: {linspace: [150, 450, 4]}
  controller.k2: [500, 1000, 2000]
  controller.gamma_d: [1.0e+5, 2.5e+5, 5.0e+5]
report: {heatmap: [controller.k1, controller.k2], metric: e_rms_m}
