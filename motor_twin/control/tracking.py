"""Tracking errors from quantized position, shared by every controller.

z1 = x - x_1d uses the position sample directly. Its derivative comes from a backward
difference of the encoder plus a first-order low-pass; the *desired* position is passed
through the very same difference and filter, so both carry the same lag and the error
derivative is not polluted by it (an undelayed desired velocity makes e_F about ten
times worse).

The feed-forward is evaluated ``preview`` samples ahead: a command computed at t_k is
applied by the drive over [t_{k+1}, t_{k+2}), centred 1.5 samples later.
"""

from __future__ import annotations

import math


class TrackingSignals:
    def __init__(self, trajectory, period_s: float, velocity_filter_hz: float, preview_samples: float):
        self._traj = trajectory
        self._ts = period_s
        self._inv_ts = 1.0 / period_s
        self._c = 1.0 - math.exp(-2.0 * math.pi * velocity_filter_hz * period_s)
        self._preview_s = preview_samples * period_s
        self.preview_s = self._preview_s   # s, t_p - t_k: where the feed-forward is evaluated
        self._x_prev = None
        self._xd_prev = 0.0
        self.v_f = 0.0     # filtered measured velocity, m/s
        self.vd_f = 0.0    # desired velocity through the same difference + filter, m/s
        self.x = 0.0
        self.xd = 0.0
        self.z1 = 0.0      # position error, m
        self.dz1 = 0.0     # its filtered derivative, m/s
        self.ff = (0.0, 0.0, 0.0, 0.0)   # desired (x, v, a, j) at the preview instant
        self.now = (0.0, 0.0, 0.0, 0.0)  # desired (x, v, a, j) at t_k

    def update(self, t: float, x: float) -> None:
        self.now = self._traj.at(t)
        xd = self.now[0]
        if self._x_prev is None:
            self._x_prev, self._xd_prev = x, xd
        c = self._c
        self.v_f += c * ((x - self._x_prev) * self._inv_ts - self.v_f)
        self.vd_f += c * ((xd - self._xd_prev) * self._inv_ts - self.vd_f)
        self._x_prev, self._xd_prev = x, xd
        self.x, self.xd = x, xd
        self.z1 = x - xd
        self.dz1 = self.v_f - self.vd_f
        self.ff = self._traj.at(t + self._preview_s)
