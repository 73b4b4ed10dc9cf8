"""The plant as a drive with no bus in between: same sampling, delay and hold as the twin.

Used for fast in-process studies and as the reference the bus loop is compared with.
"""

from __future__ import annotations

from drivers.base import Drive, DriveFault


class DirectDrive(Drive):
    name = "direct"

    def __init__(self, plant, period_s: float, watchdog_cycles: int | None = None):
        self.plant = plant
        self.period_s = period_s
        self.watchdog_cycles = watchdog_cycles   # None: hold the force through any gap
        self._periods = None      # sample index of the last read (None before the first)
        self._active_N = 0.0      # force applied from the last SYNC on
        self._target_N = 0.0      # last force written by the controller

    def read(self, t_s: float) -> tuple[float, float]:
        plant = self.plant
        k = round(t_s / self.period_s)
        if self._periods is not None:
            # [t_{k-1}, t_k) under the held force; when a realtime clock skipped cycles, the
            # motor lives through all of them under that force, as on the twin drive -- up to
            # its watchdog, where the twin would fault
            gap = max(1, k - self._periods)
            wd = self.watchdog_cycles
            for _ in range(gap if wd is None else min(gap, wd)):
                plant.advance(self._active_N, self.period_s)
            if wd is not None and gap > wd:
                self._target_N = self._active_N = 0.0
                raise DriveFault(f"in-process drive: no cycle for {gap} periods ({gap - 1} missed) before "
                                 f"t = {t_s:.4f} s, more than drive.watchdog_cycles ({wd}); the force was zeroed as a "
                                 f"drive's SYNC watchdog would (raise drive.watchdog_cycles on this machine)")
        self._periods = k
        self._active_N = self._target_N                   # the command written at k-1 takes effect
        return plant.encoder_position_m(), plant.applied_force_N

    def write(self, force_N: float, demand_m: float | None = None) -> None:
        self._target_N = force_N

    def disable(self) -> None:
        self._target_N = self._active_N = 0.0
