"""The gantry's beam between its two parallel axes, as a spring and damper on the skew.

    F1 = -k (y1 - y2) - c (v1 - v2) + Fr(t),    F2 = -F1

(k: ``beam_stiffness_N_per_m``, c: ``beam_damping_N_s_per_m``, Fr: the racking force pair).
The forces are computed once a cycle from the two plants' states at the cycle's start and
held on each plant as an external force over that cycle: explicit, one rule wherever the
plants are stepped (in-process, or the twin serving several nodes, which calls
``before_step(plants)`` once per SYNC), so every path gives the same floats.
"""

from __future__ import annotations

import math


class BeamCoupling:
    """The beam of ``gantry`` (a config ``Gantry``) between plants ``first`` and ``second``
    (their indices in the list handed to ``before_step``)."""

    def __init__(self, gantry, first: int, second: int):
        self.k = gantry.beam_stiffness_N_per_m
        self.c = gantry.beam_damping_N_s_per_m
        self.racking = gantry.racking
        self.first, self.second = first, second
        self.beam_force_N = 0.0          # the last force on the first axis (the second has its negative)

    def racking_N(self, t_s: float) -> float:
        """The racking force pair's force on the first axis at t_s, N."""
        r = self.racking
        if r.kind == "constant":
            return r.value
        if r.kind == "step":
            return r.value if t_s >= r.at_s else 0.0
        return r.amplitude * math.sin(2.0 * math.pi * r.frequency_hz * t_s)

    def before_step(self, plants) -> None:
        """Set both plants' external force for the sample they are about to integrate."""
        a, b = plants[self.first], plants[self.second]
        f = (-self.k * (a.position_m - b.position_m) - self.c * (a.velocity_m_s - b.velocity_m_s)
             + self.racking_N(a.t_s))
        a.external_force_N = f
        b.external_force_N = -f
        self.beam_force_N = f
