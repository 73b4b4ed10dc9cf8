"""Theorem 1's run-time check at n = 2, one sample at a time (control/robust.py explains it).

Written in the subset of Python numba compiles, like ``control/law_step.py``: the report
(``robust._rigid_report``) runs these functions as they are over the recorded samples, the
batch kernel runs their compiled forms (``batch/compiled_control.py``) as the loop goes, so
both paths compute the same floats. Sf is applied by the caller (no function is passed in:
numba would refuse to cache its caller), so ``lumped_uncertainty`` takes Sf's values.

State of the check, ``acc[R_*]`` (``NRUN``), from ``run_time_start``: ``R_H_MAX`` h_max over
the samples so far (N), ``R_Z1_0`` and ``R_Z2_0`` |z1(0)| and |z2(0)|, ``R_E1`` and ``R_E2``
exp(-k1 t) and exp(-lambda t) at the last sample (or where their value cannot matter: see
``run_time_check``), ``R_MARGIN`` the least 1 - |z| / bound,
``R_TRIP`` the stamp of the first sample outside the bound (-1: none), ``R_STARTED`` 1.0
once the first sample was seen.
"""

from __future__ import annotations

import math

from motor_twin.control.compensation import STATE

(R_H_MAX, R_Z1_0, R_Z2_0, R_E1, R_E2, R_MARGIN, R_TRIP, R_STARTED) = range(8)
NRUN = 8
TOLERANCE = 1.0 + 1e-9      # a sample on the bound is inside it (rounding of the recorded signals)


def lumped_uncertainty(code, p0, v, sf_v, dz1, sf_vd, sf_x, lo, hi, diff_gain, fast_N, delta_N):
    """h: a bound on |w| of the error dynamics M z2' = -(k2 + ks2) z2 + w at one sample, in N
    (floats, or numpy arrays of samples uncompiled).

    ``p0``, ``v``: the compensation's inertia row and the velocity its B and A_f rows take
    (``compensation.inertia_row_and_velocity``), ``sf_v`` = Sf(v); ``dz1`` the velocity
    error, ``sf_vd`` = Sf(x1d'), ``sf_x`` = Sf(x1d' + dz1); ``diff_gain`` the coefficient of
    ``compensation.linear_difference_gain``; ``fast_N`` the fast term's bound d_cM (DIARC; 0
    for the others), ``delta_N`` the design's bound delta on the uncertain nonlinearity."""
    h = abs(p0) * (hi[0] - lo[0]) + abs(v) * (hi[1] - lo[1]) + abs(sf_v) * (hi[2] - lo[2]) + (hi[3] - lo[3])
    if code != STATE:            # (phi_c - phi_x)' theta over the box, control/compensation.py
        h = h + (diff_gain * abs(dz1) + hi[2] * abs(sf_x - sf_vd))
    return (h + fast_N) + delta_N


def run_time_constants(k2, ks2, lo, hi):
    """(lambda = 2 k2 / M_max, M_max / M_min, 4 ks2 k2) of ``run_time_check``, from the gains and
    the bounds of the parameter box (Assumption 1; the mass is theta[0])."""
    return 2.0 * k2 / hi[0], hi[0] / lo[0], 4.0 * ks2 * k2


def run_time_start(acc):
    """Reset the check's state (``acc``, NRUN floats) before a run's first sample."""
    for i in range(NRUN):
        acc[i] = 0.0
    acc[R_E1] = 1.0
    acc[R_E2] = 1.0
    acc[R_MARGIN] = math.inf
    acc[R_TRIP] = -1.0


def run_time_check(acc, t, az1, az2, h, lam, k1, ratio, four_ks2_k2, stamp):
    """Advance the check by one sample at time ``t`` (s) with |z1| = ``az1``, |z2| = ``az2``
    and h = ``h``: h_max so far, then (after the first sample, where the bound is the sample
    itself) the sample against the bounds

        |z2| <= sqrt(exp(-lam t) z2(0)^2 + r (1 - exp(-lam t))),
        |z1| <= exp(-k1 t) |z1(0)| + sqrt(max(z2(0)^2, r)) / k1,   r = (M_max / M_min) h_max^2 / (4 ks2 k2)

    with ``lam`` = 2 k2 / M_max, ``ratio`` = M_max / M_min and ``four_ks2_k2`` = 4 ks2 k2.
    ``stamp`` is what is recorded as the first sample outside (a time or a sample index)."""
    if h > acc[R_H_MAX]:
        acc[R_H_MAX] = h
    if acc[R_STARTED] == 0.0:
        acc[R_STARTED] = 1.0
        acc[R_Z1_0] = az1
        acc[R_Z2_0] = az2
        return
    # exp(-lam t) and exp(-k1 t) fall monotonically: once 0.0, they stay 0.0. Each is skipped
    # where it cannot change a float below (two exp a sample are most of the check's cost):
    # e1 only multiplies |z1(0)|, so with z1(0) = 0 it is not needed; with z2(0) = 0, e2 only
    # enters as 1 - e2, which is 1.0 exactly once e2 < 2^-54, so e2 is held at 0.0 from the
    # first e2 < 1e-17 (later samples' e2 are smaller still, by exp(-lam Ts) each).
    z2_0 = acc[R_Z2_0]
    if acc[R_E2] != 0.0:
        acc[R_E2] = math.exp(-lam * t)
        if z2_0 == 0.0 and acc[R_E2] < 1e-17:
            acc[R_E2] = 0.0
    if acc[R_E1] != 0.0 and acc[R_Z1_0] != 0.0:
        acc[R_E1] = math.exp(-k1 * t)
    e1 = acc[R_E1]
    e2 = acc[R_E2]
    h_max = acc[R_H_MAX]
    r = ratio * h_max * h_max / four_ks2_k2
    bz2 = math.sqrt(e2 * z2_0 * z2_0 + r * (1.0 - e2))
    bz1 = e1 * acc[R_Z1_0] + math.sqrt(max(z2_0 * z2_0, r)) / k1
    # 1 - |z| / bound at each bound; a zero bound as numpy's division meets it (-inf outside, nan at 0 / 0)
    if bz2 != 0.0:
        m2 = 1.0 - az2 / bz2
    else:
        m2 = math.nan if az2 == 0.0 else -math.inf
    if bz1 != 0.0:
        m1 = 1.0 - az1 / bz1
    else:
        m1 = math.nan if az1 == 0.0 else -math.inf
    m = min(m2, m1)
    if m < acc[R_MARGIN]:
        acc[R_MARGIN] = m
    if acc[R_TRIP] < 0.0 and (az2 > bz2 * TOLERANCE or az1 > bz1 * TOLERANCE):
        acc[R_TRIP] = stamp


def run_time_bounds(h_max, z1_0, z2_0, k1, k2, ks2, ratio):
    """The whole run's bounds from its h_max: (eps_c (22) in W, sup |z2| bound in m/s, sup |z1|
    bound in m), the sup of the per-sample bounds above (at the run's h_max)."""
    eps_c = h_max * h_max / (4.0 * ks2)
    r = ratio * (h_max * h_max) / (4.0 * ks2 * k2)
    z2_sup = math.sqrt(max(z2_0 * z2_0, r))
    return eps_c, z2_sup, z1_0 + z2_sup / k1
