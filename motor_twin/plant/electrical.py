"""Linear motor with electrical dynamics: voltage input, winding current as a state.

    L i' = u - R i - Ke x'
    M x'' = Kf i - B x' - Af Sf(x') + dn + Fr(x) + d(t)

u is the drive's output voltage (limited to +/- voltage_limit), held between samples;
(x, v, i) advance by the same fixed-step RK4 as the rigid twin. At each sample the drive
measures the current (quantized by the current sensor) and reports it as "force actual"
Kf * i (what CiA 402 object 0x6077 carries), so the measurement can travel over the bus
unchanged; ``applied_force_N`` is that report.
"""

from __future__ import annotations


from motor_twin.plant.motor import LinearMotor


class ElectricalMotor(LinearMotor):
    def __init__(self, motor, encoder, period_s: float, seed: int = 0):
        self.inductance_H = motor.inductance
        self.resistance_Ohm = motor.resistance
        self.back_emf_V_s_m = motor.back_emf
        self.force_constant_N_A = motor.force_constant
        self.voltage_limit_V = motor.voltage_limit
        self.current_resolution_A = motor.current_resolution
        self.current_A = 0.0
        self.applied_voltage_V = 0.0
        super().__init__(motor, encoder, period_s, seed)
        self.command_limit = motor.voltage_limit          # the input here is a voltage

    def _update_truth(self) -> None:
        super()._update_truth()
        self.true_parameters = self.true_parameters + [self.inductance_H, self.resistance_Ohm,
                                                       self.back_emf_V_s_m]

    def _derivs(self, t, x, v, i, u):
        di = (u - self.resistance_Ohm * i - self.back_emf_V_s_m * v) / self.inductance_H
        a = self.acceleration(t, x, v, self.force_constant_N_A * i)   # rigid body under Kf i
        return v, a, di

    def advance(self, voltage_V: float, dt_s: float) -> None:
        """Hold the (limited) voltage for dt_s and integrate (x, v, i) with fixed-step RK4."""
        if self.t_s >= self._next_event_s:
            self._update_truth()
        u = self.clamp(voltage_V)
        self.applied_voltage_V = u
        self._disturbance.advance()
        h = dt_s / self._substeps
        t, x, v, i = self.t_s, self.position_m, self.velocity_m_s, self.current_A
        f = self._derivs
        for _ in range(self._substeps):
            k1 = f(t, x, v, i, u)
            k2 = f(t + 0.5 * h, x + 0.5 * h * k1[0], v + 0.5 * h * k1[1], i + 0.5 * h * k1[2], u)
            k3 = f(t + 0.5 * h, x + 0.5 * h * k2[0], v + 0.5 * h * k2[1], i + 0.5 * h * k2[2], u)
            k4 = f(t + h, x + h * k3[0], v + h * k3[1], i + h * k3[2], u)
            x += h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]) / 6.0
            v += h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]) / 6.0
            i += h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]) / 6.0
            t += h
        self.t_s += dt_s
        self.position_m, self.velocity_m_s, self.current_A = x, v, i
        self.applied_force_N = self.force_constant_N_A * self.measured_current_A()

    def measured_current_A(self) -> float:
        """The drive's current sensor: rounded to its resolution (0: exact)."""
        q = self.current_resolution_A
        return round(self.current_A / q) * q if q > 0 else self.current_A
