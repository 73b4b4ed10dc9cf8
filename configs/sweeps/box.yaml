# DIARC vs IARC vs DARC over the parameter box of Assumption 1 (configs/default.yaml's bounds),
# with force ripple and a 15 N step (configs/disturbed.yaml). 700 samples x 3 controllers.
base: ../disturbed.yaml
samples: 700
seed: 1
axes:
  motor.mass: {uniform: [1.25, 4.25]}
  motor.viscous: {uniform: [5.0, 17.5]}
  motor.coulomb: {uniform: [2.5, 10.0]}
  controller.kind: [diarc, iarc, darc]
report: {heatmap: [motor.mass, motor.coulomb], metric: e_rms_m}
