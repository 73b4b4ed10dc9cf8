# A healthy axis into the summer: the hall warms 0.1 K a session on top of the daily cycle,
# nothing wears. Its baseline (the first 20 sessions) sees 25 +- 5 C; later sessions run up
# to 40 C, where viscous friction is some 6 % lower. `motor-twin health summer.db` with the
# temperature in the baseline, and with --without-conditions (docs/health.md).
base: ../default.yaml
sessions: 150
seed: 3
controllers: [diarc, iarc]
conditions:
  temperature_C: {mean: 25, amplitude: 5, period_sessions: 20, trend_per_session: 0.1}
temperature_coefficients: {motor.viscous: -0.005, motor.coulomb: -0.002}   # per K, relative
nuisance: {motor.viscous: 0.03, motor.coulomb: 0.03}                        # relative sd per session
