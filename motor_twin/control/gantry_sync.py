"""The synchronising term of a gantry's two parallel axes: what holds the skew e = y1 - y2.

- ``cross_coupling``: each axis keeps its own controller on its own measurement; a PD force
  on the skew is added to both commands with opposite signs,
      u1 += -(kp e + kd e'),   u2 += +(kp e + kd e').
- ``mean_difference``: the axes are driven in the mean and difference coordinates: both
  controllers track the desired position with the mean (y1 + y2) / 2 as their measurement,
  and the same PD force on the skew (the difference coordinate's loop) goes to both with
  opposite signs.
- ``none``: two independent axes (the beam alone couples them).

e' is the backward difference of the measured skew over one period (the encoders' step over
a period: kd times it stays a few newtons at 1 um and 1 kHz with the default kd).
"""

from __future__ import annotations


class GantrySync:
    def __init__(self, gantry, first: int, second: int, period_s: float):
        self.kind = gantry.sync
        self.kp, self.kd = gantry.sync_kp_N_per_m, gantry.sync_kd_N_s_per_m
        self.first, self.second = first, second
        self.inv_ts = 1.0 / period_s
        self._last_skew = None
        self.term_N = 0.0                   # the last term added to the first axis's command
        self._given = None

    def measurements(self, xs: list[float]) -> list[float]:
        """What each controller is given as its position this cycle."""
        if self.kind != "mean_difference":
            return xs
        mean = 0.5 * (xs[self.first] + xs[self.second])
        out = self._given
        if out is None or len(out) != len(xs):
            out = self._given = list(xs)          # once: the loop allocates nothing per cycle
        else:
            out[:] = xs
        out[self.first] = out[self.second] = mean
        return out

    def add_terms(self, commands: list[float], xs: list[float]) -> None:
        """Add the skew's PD force to both commands (in place), with opposite signs."""
        if self.kind == "none":
            return
        skew = xs[self.first] - xs[self.second]
        last = skew if self._last_skew is None else self._last_skew
        self._last_skew = skew
        f = self.kp * skew + self.kd * (skew - last) * self.inv_ts
        commands[self.first] -= f
        commands[self.second] += f
        self.term_N = -f
