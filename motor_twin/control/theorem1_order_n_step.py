"""Theorem 1's run-time check at n = 3, one sample at a time: V of the recorded z1, z2, z3
against the bound (29) of the a priori design (control/general/apriori.py).

V = 1/2 sum c_i m_i z_i^2 at the twin's inertias m_i. Between payload changes the inertias
are constant and, with lambda_v the inf over the box Omega, Yao's DIARC paper, eq. (28) gives
V' <= -lambda_v V + eps_v, so (29):

    V(t) <= exp(-lambda_v (t - t_s)) B_s + eps_v / lambda_v (1 - exp(-lambda_v (t - t_s)))

from the bound B_s at the segment's start t_s (B_0 = V(0), the design's). At a payload
change the mass channel's m_i becomes m_i' and V jumps: V+ = V- + sum_i c_i (m_i' - m_i)
z_i^2 / 2 <= rho V-, rho = max(1, max_i m_i' / m_i); the bound restarts there from rho times
its value. A sample is outside when V exceeds the bound, or a |z_i| leaves the state region
the a priori h was taken over. The margin is 1 - sqrt(V / bound) (in the units of z, as at
n = 2) or 1 - |z_i| / Z_i, the least over the run (negative once outside).

Written in the subset of Python numba compiles: the report (``robust._order_n_report``)
runs it as it is over the recorded samples, the derived batch loop (batch/kernel_derived.py)
runs its compiled form as the loop goes, so both compute the same floats.

Constants ``k[K_*]`` (NK, from ``order_n_check_constants`` in control/robust.py) and state
``acc[A_*]`` (NA, from ``order_n_check_start``).
"""

from __future__ import annotations

import math

Z3_CHANNEL = "z3_A"      # the recorder's channel of z3 (the electrical motor: a current error)

(K_LAM, K_EPS, K_V0, K_W1, K_W2, K_W3, K_W1_AFTER, K_W2_AFTER, K_W3_AFTER, K_JUMP_AT, K_RHO,
 K_Z1, K_Z2, K_Z3) = range(14)
NK = 14                  # K_W*: c_i m_i before and after the change; K_Z*: the state region
(A_BS, A_TS, A_JUMPED, A_TOP, A_MARGIN, A_TRIP, A_VMAX) = range(7)
NA = 7
TOLERANCE = 1.0 + 1e-9   # a sample on the bound is inside it (rounding of the recorded signals)


def order_n_check_start(acc, k):
    """Reset the check's state before a run's first sample: the bound starts at V(0)."""
    acc[A_BS] = k[K_V0]
    acc[A_TS] = 0.0
    acc[A_JUMPED] = 0.0
    acc[A_TOP] = -math.inf
    acc[A_MARGIN] = math.inf
    acc[A_TRIP] = -1.0
    acc[A_VMAX] = 0.0


def order_n_check(acc, k, t, z1, z2, z3, stamp):
    """Advance the check by the sample at ``t`` (s); ``stamp`` is what is kept as the first
    sample outside (a time). Only where lambda_v > 0 (the caller's test)."""
    lam, eps = k[K_LAM], k[K_EPS]
    if acc[A_JUMPED] == 0.0 and t >= k[K_JUMP_AT]:
        e = math.exp(-lam * (k[K_JUMP_AT] - acc[A_TS]))
        acc[A_BS] = k[K_RHO] * (e * acc[A_BS] + eps / lam * (1.0 - e))
        acc[A_TS] = k[K_JUMP_AT]
        acc[A_JUMPED] = 1.0
    if acc[A_JUMPED] == 0.0:
        v = 0.5 * (k[K_W1] * (z1 * z1) + k[K_W2] * (z2 * z2) + k[K_W3] * (z3 * z3))
    else:
        v = 0.5 * (k[K_W1_AFTER] * (z1 * z1) + k[K_W2_AFTER] * (z2 * z2) + k[K_W3_AFTER] * (z3 * z3))
    e = math.exp(-lam * (t - acc[A_TS]))
    bound = e * acc[A_BS] + eps / lam * (1.0 - e)                       # (29)
    if bound > acc[A_TOP]:
        acc[A_TOP] = bound
    if v > acc[A_VMAX]:
        acc[A_VMAX] = v
    if bound > 0.0:
        m = 1.0 - math.sqrt(v / bound)
    else:
        m = math.nan if v == 0.0 else -math.inf
    az1, az2, az3 = abs(z1), abs(z2), abs(z3)
    # the region's margins (its edges are positive: an a priori region has Z_i > 0)
    m = min(m, 1.0 - az1 / k[K_Z1], 1.0 - az2 / k[K_Z2], 1.0 - az3 / k[K_Z3])
    if m < acc[A_MARGIN]:
        acc[A_MARGIN] = m
    if acc[A_TRIP] < 0.0 and (v > bound * TOLERANCE or az1 > k[K_Z1] * TOLERANCE
                              or az2 > k[K_Z2] * TOLERANCE or az3 > k[K_Z3] * TOLERANCE):
        acc[A_TRIP] = stamp
