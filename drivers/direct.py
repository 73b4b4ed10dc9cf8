"""The plant as a drive with no bus in between: same sampling, delay and hold as the twin.

Used for fast in-process studies and as the reference the bus loop is compared with. Its
command interface is the plant's input: force (N) for the rigid motor, voltage (V) for
the motor with electrical dynamics; either way it reports the force applied.
"""

from __future__ import annotations

from drivers.base import Drive, DriveFault


class DirectDrive(Drive):
    name = "direct"

    def __init__(self, plant, period_s: float, watchdog_cycles: int | None = None):
        self.plant = plant
        self.command_interface = "voltage_V" if hasattr(plant, "applied_voltage_V") else "force_N"
        self.period_s = period_s
        self.watchdog_cycles = watchdog_cycles   # None: hold the command through any gap
        self._periods = None      # sample index of the last read (None before the first)
        self._active = 0.0        # command applied from the last SYNC on
        self._target = 0.0        # last command written by the controller

    def true_parameters(self) -> list[float]:
        """The plant's true parameters now: the in-process twin's probe for the report."""
        return self.plant.true_parameters

    def read(self, t_s: float) -> tuple[float, float]:
        plant = self.plant
        k = round(t_s / self.period_s)
        if self._periods is not None:
            # [t_{k-1}, t_k) under the held command; when a realtime clock skipped cycles, the
            # motor lives through all of them under that command, as on the twin drive -- up to
            # its watchdog, where the twin would fault
            gap = max(1, k - self._periods)
            wd = self.watchdog_cycles
            for _ in range(gap if wd is None else min(gap, wd)):
                plant.advance(self._active, self.period_s)
            if wd is not None and gap > wd:
                self._target = self._active = 0.0
                raise DriveFault(f"in-process drive: no cycle for {gap} periods ({gap - 1} missed) before "
                                 f"t = {t_s:.4f} s, more than drive.watchdog_cycles ({wd}); the command was zeroed "
                                 f"as a drive's SYNC watchdog would (raise drive.watchdog_cycles on this machine)")
        self._periods = k
        self._active = self._target                       # the command written at k-1 takes effect
        return plant.encoder_position_m(), plant.applied_force_N

    def write(self, command: float, demand_m: float | None = None) -> None:
        self._target = command

    def disable(self) -> None:
        self._target = self._active = 0.0
