# The default session on an axis with stiction: the twin's friction sticks at rest below
# 9 N of static friction and falls along a Stribeck curve (10 mm/s) to the 6.25 N Coulomb
# level; the controllers keep their smooth model (viscous + Coulomb x tanh(v / 1 mm/s)),
# so this is the comparison under a friction the model does not have.
motor:
  friction_model: stiction
  static_friction: 9.0     # N, breakaway force (Coulomb 6.25 N)
  stribeck_velocity: 0.01  # m/s
