"""Proven bounds on the derivatives of one coordinate of an XY path (control/path.py) over
the whole motion: L_k >= sup_t |x^(k+1)(t)|, for the sampled enclosure of
control/general/trajectory_enclosure.py.

The coordinate is x(t) = C(p(t)), C one coordinate of the curve and p the smooth phase. By Faa
di Bruno's formula x^(m) is a sum over the partitions of m: a partition with c_i blocks of
size i (j = sum c_i blocks) contributes m! / prod(c_i! (i!)^c_i) C^(j)(p) prod (p^(i))^c_i.
Every coefficient is positive, so with each factor replaced by its sup over the motion (the
curve's ``derivative_bound``, the phase's ``derivative_bounds``) the sum bounds |x^(m)| at
every instant: during the ramps, the cruise and the hold after the end (where x is at rest).
x''' is continuous (p''' is 0 where the ramps meet the cruise and at both ends) and x'''' is
bounded on each piece, so L_3 bounds the slope of x''' across the pieces too.
"""

from __future__ import annotations

import math


def partitions(m: int):
    """The partitions of m as {block size: count}."""
    def parts(rest, largest):
        if rest == 0:
            yield {}
            return
        for size in range(min(rest, largest), 0, -1):
            for tail in parts(rest - size, size):
                out = dict(tail)
                out[size] = out.get(size, 0) + 1
                yield out
    yield from parts(m, m)


def faa_di_bruno_bound(m: int, outer: list[float], inner: list[float]) -> float:
    """A bound on |(C o p)^(m)| from ``outer[j - 1]`` >= sup |C^(j)| and ``inner[i - 1]`` >=
    sup |p^(i)|, j, i = 1..m."""
    total = 0.0
    for counts in partitions(m):
        coeff = math.factorial(m)
        term = outer[sum(counts.values()) - 1]
        for size, count in counts.items():
            coeff //= math.factorial(count) * math.factorial(size) ** count
            term *= inner[size - 1] ** count
        total += coeff * term
    return total


def path_slopes(curve, axis: int, order: int) -> list[float]:
    """L_k >= sup_t |x^(k + 1)(t)|, k = 0..``order``, of coordinate ``axis`` of ``curve`` (an
    ``XYPathCurve`` of a circle, a line or a figure eight: one with a phase)."""
    top = order + 1
    inner = curve.phase.derivative_bounds(top)
    outer = [curve.curve.derivative_bound(axis, j) for j in range(1, top + 1)]
    return [faa_di_bruno_bound(k + 1, outer, inner) * (1.0 + 1e-9) for k in range(order + 1)]
