"""Physics of the linear motor: no I/O, no clocks. Knows the true parameters."""

from motor_twin.plant.disturbance import DisturbanceSum
from motor_twin.plant.motor import LinearMotor

__all__ = ["LinearMotor", "DisturbanceSum"]
