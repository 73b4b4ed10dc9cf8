"""Additive force disturbances d(t): constant, step, sinusoid, band-limited random."""

from __future__ import annotations

import math
import random


class DisturbanceSum:
    """Sum of configured disturbances, evaluated at time t in newtons.

    The random component is white noise through a first-order low-pass, advanced once
    per control sample by :meth:`advance` and held in between (zero-order hold), so the
    integrator sees a smooth, reproducible signal for a given seed.
    """

    def __init__(self, items, period_s: float, seed: int):
        self._constant = 0.0
        self._steps = []            # (at_s, value_N)
        self._sines = []            # (amplitude_N, omega_rad_s, phase_rad)
        self._randoms = []          # [a, b, state]  state' = a state + b w
        self._rng = random.Random(seed)
        for d in items:
            if d.kind == "constant":
                self._constant += d.value
            elif d.kind == "step":
                self._steps.append((d.at_s, d.value))
            elif d.kind == "sine":
                self._sines.append((d.amplitude, 2.0 * math.pi * d.frequency_hz, d.phase))
            elif d.kind == "random":
                a = math.exp(-2.0 * math.pi * d.bandwidth_hz * period_s)
                # scale white noise so the filtered signal has rms = amplitude
                b = d.amplitude * math.sqrt(1.0 - a * a)
                self._randoms.append([a, b, 0.0])
        self._held_random = 0.0
        self.has_sines = bool(self._sines)
        self.is_zero = not (self._constant or self._steps or self._sines or self._randoms)

    def advance(self) -> None:
        """Step the band-limited noise by one control sample."""
        total = 0.0
        for r in self._randoms:
            r[2] = r[0] * r[2] + r[1] * self._rng.gauss(0.0, 1.0)
            total += r[2]
        self._held_random = total

    def step_times(self) -> list[float]:
        return [at for at, _ in self._steps]

    def constant_part(self, t: float) -> float:
        """The constant and step components active at t (what an offset estimate sees)."""
        return self._constant + sum(v for at, v in self._steps if t >= at)

    def __call__(self, t: float) -> float:
        f = self._constant + self._held_random
        for at, value in self._steps:
            if t >= at:
                f += value
        for amp, w, ph in self._sines:
            f += amp * math.sin(w * t + ph)
        return f
