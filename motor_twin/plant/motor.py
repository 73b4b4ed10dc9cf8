"""Rigid-body epoxy-core linear motor with friction, ripple and disturbances.

    M x'' = u - B x' - Af Sf(x') + dn + Fr(x) + d(t)

(the motor model of the paper's application, ref. [10]), in SI units: u is the force
applied by the drive in N after its force limit, Sf a smooth sign, Fr a position-periodic
ripple. Between control samples the force is held (zero-order hold) and the state is
advanced by fixed-step RK4 (``plant/rigid_step.py``). ``motor.friction_model: stiction``
replaces the smooth friction with stick-slip (Karnopp, Stribeck curve: ``plant/stiction.py``).

``LinearMotor`` keeps the plant's arrays (``plant/layout.py``) and calls the compiled step
function the batch kernel calls, so the twin, the in-process drive and the batch engine
integrate with the same code.
"""

from __future__ import annotations

from motor_twin.plant.saturation import clamp
from motor_twin.plant.disturbance import DisturbanceSum
from motor_twin.plant.layout import (
    P_COUL, P_LIMIT, P_VISC, S_APPLIED, S_MASS, S_T, S_TRUTH_OFFSET, S_V, S_X,
    initial_state, plant_arrays)
from motor_twin.plant.rigid_step import acceleration, encoder_counts, update_truth
from motor_twin.plant.step import plant_advance


class LinearMotor:
    """The plant. ``advance(force_N, dt_s)`` integrates; ``encoder_position_m()`` samples."""

    def __init__(self, motor, encoder, period_s: float, seed: int = 0):
        self.par, self.ripple, self.steps, self.sines = plant_arrays(motor, encoder)
        self.state = initial_state(self.par)
        self.viscous = motor.viscous
        self.coulomb = motor.coulomb
        self.offset_N = motor.offset
        self.force_limit_N = motor.force_limit
        self.command_limit = float(self.par[P_LIMIT])   # the input's limit (volts for the electrical motor)
        self.resolution_m = encoder.resolution
        # a force from outside the axis held over the next sample, N: the gantry beam's pull
        # (plant/coupling.py), set once per cycle before the plant steps
        self.external_force_N = 0.0
        self._disturbance = DisturbanceSum(motor, self.par, self.steps, self.sines, period_s, seed)
        update_truth(self.state, self.par, self.steps)
        self.stick_slip = None
        if motor.friction_model == "stiction":
            from motor_twin.plant.stiction import StickSlip

            self.stick_slip = StickSlip(self, motor)
        # compile the step (or load it from numba's cache) now, on a copy of the state: a
        # first call inside the loop would charge seconds of compilation to the session's
        # first cycle and to its simulated-seconds-per-wall-second figure
        plant_advance(self.state.copy(), self.par, self.ripple, self.steps, self.sines, 0.0, 0.0, 0.0)

    # the state lives in ``state`` (the step functions' array); these read and set it
    t_s = property(lambda self: float(self.state[S_T]), lambda self, v: self._set(S_T, v))
    position_m = property(lambda self: float(self.state[S_X]), lambda self, v: self._set(S_X, v))
    velocity_m_s = property(lambda self: float(self.state[S_V]), lambda self, v: self._set(S_V, v))
    applied_force_N = property(lambda self: float(self.state[S_APPLIED]))
    mass_kg = property(lambda self: float(self.state[S_MASS]))

    def _set(self, slot: int, value: float) -> None:
        self.state[slot] = value

    @property
    def true_parameters(self) -> list[float]:
        """[mass, viscous, coulomb, offset] now: the mass after a payload change; the offset
        an estimator can see is dn plus the constant and step disturbances that have occurred."""
        st, par = self.state, self.par
        return [float(st[S_MASS]), float(par[P_VISC]), float(par[P_COUL]), float(st[S_TRUTH_OFFSET])]

    def clamp(self, command: float) -> float:
        """The command the drive can apply: force (N) here, voltage (V) for the electrical motor."""
        return clamp(command, self.command_limit)

    def acceleration(self, t: float, x: float, v: float, u: float) -> float:
        """x'' for state (x, v) at time t under applied force u (the model equation)."""
        return acceleration(self.par, self.ripple, self.steps, self.sines, float(self.state[S_MASS]), t, x, v, u,
                            self._disturbance.held_random + self.external_force_N)

    def advance(self, force_N: float, dt_s: float) -> None:
        """Hold the (limited) force for dt_s and integrate with fixed-step RK4."""
        d = self._disturbance
        d.advance()
        # the external force enters where the sample's random disturbance does: an additive
        # force held over the sample (0.0 on a lone axis, the same floats as without it)
        plant_advance(self.state, self.par, self.ripple, self.steps, self.sines, force_N, dt_s,
                      d.held_random + self.external_force_N)

    def encoder_counts(self) -> int:
        """Quantized position in encoder increments (floor, like an incremental counter)."""
        return encoder_counts(float(self.state[S_X]), self.resolution_m)

    def encoder_position_m(self) -> float:
        return self.encoder_counts() * self.resolution_m
