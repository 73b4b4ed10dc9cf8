# The life of an axis, simulated: 150 sessions of the default session, each with that day's
# true plant. `motor-twin health simulate configs/life/wear.yaml -o wear.db`, then
# `motor-twin health wear.db`. Keys: motor_twin/health/life.py, docs/health.md.
base: ../default.yaml
sessions: 150
seed: 3
controllers: [diarc, iarc, darc]     # one history each, same plants
conditions:
  temperature_C: {mean: 30, amplitude: 5, period_sessions: 20}
temperature_coefficients: {motor.viscous: -0.005, motor.coulomb: -0.002}   # per K, relative
nuisance: {motor.viscous: 0.03, motor.coulomb: 0.03}                        # relative sd per session
drift:
  - {key: motor.viscous, from_session: 100, per_session: 0.01}             # +1 % a session
  - {key: motor.mass, at_session: 130, step: 1.0}                          # payload +1 kg
