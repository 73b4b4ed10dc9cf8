"""The compiled forms of the control functions the batch kernel shares with the scalar loop.

``control/projection.adapt_into``, ``control/estimator_step.py``, ``control/law_step.py``,
``control/compensation.py``'s rows, ``control/theorem1_step.py``,
``control/online_excitation_step.py`` and ``control/trajectory_eval.py`` are written in the
subset of Python numba compiles; the scalar controllers and the report run them as they are,
the kernel through the dispatchers made here (so ``control`` itself never imports numba),
compiled by ``plant/compile_cache.leaf``: without numba's reference counts, which cost the
kernel's sample loop more than the arithmetic (that function says why they can go).
"""

from __future__ import annotations

import math

from numba import njit

from motor_twin.control.compensation import STATE, inertia_row_and_velocity, linear_difference_gain
from motor_twin.control.estimator_step import (
    filter_gain, gradient_gain, least_squares_covariance, least_squares_gain, prediction_error,
    regressor_differences, regressor_filter, regressor_reset)
from motor_twin.control.online_excitation_step import (
    negative_pivots, online_add4, online_fold_gram, online_since, schur_diagonal)
from motor_twin.control.law_step import (
    arc_step, darc_gain, pid_step, tracking_step)
from motor_twin.control.projection import adapt_into
from motor_twin.control.theorem1_step import (
    R_H_MAX, lumped_uncertainty, run_time_check, run_time_constants, run_time_start)
from motor_twin.control.trajectory_eval import KIND_PIECEWISE, piecewise_at, sinusoid_at
from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.rigid_step import smooth_sign


adapt_into_compiled = leaf(adapt_into)
piecewise_at_compiled = leaf(piecewise_at)
sinusoid_at_compiled = leaf(sinusoid_at)
filter_gain_compiled = leaf(filter_gain)
regressor_differences_compiled = leaf(regressor_differences)
regressor_filter_compiled = leaf(regressor_filter)
regressor_reset_compiled = leaf(regressor_reset)
prediction_error_compiled = leaf(prediction_error)
least_squares_gain_compiled = leaf(least_squares_gain)
least_squares_covariance_compiled = leaf(least_squares_covariance)
gradient_gain_compiled = leaf(gradient_gain)
inertia_row_and_velocity_compiled = njit(cache=True, inline="always")(inertia_row_and_velocity)
linear_difference_gain_compiled = leaf(linear_difference_gain)
tracking_step_compiled = leaf(tracking_step)
arc_step_compiled = leaf(arc_step)
darc_gain_compiled = leaf(darc_gain)
pid_step_compiled = leaf(pid_step)
lumped_uncertainty_compiled = leaf(lumped_uncertainty)
run_time_constants_compiled = leaf(run_time_constants)
run_time_start_compiled = leaf(run_time_start)
run_time_check_compiled = leaf(run_time_check)
online_add4_compiled = leaf(online_add4)
online_fold_gram_compiled = leaf(online_fold_gram)
negative_pivots_compiled = leaf(negative_pivots)
schur_diagonal_compiled = leaf(schur_diagonal)
online_since_compiled = leaf(online_since)


@leaf
def trajectory_at(kind, t, breaks, coeffs, nb, end, terms, nterm, ramp, cursor):
    """(x, v, a, j) of either kind of trajectory (``control/trajectory_eval.KIND_*``)."""
    if kind == KIND_PIECEWISE:
        return piecewise_at_compiled(t, breaks, coeffs, nb, end, cursor)
    return sinusoid_at_compiled(t, terms, nterm, ramp)


# ap[AP_*]: what the rigid Theorem 1 checks carry from sample to sample: max |z1'| (against the
# a priori bound's state region), the least eps_v / lambda_v for which every sample so far is
# inside (29), exp(-lambda_v t) (held at 0.0 once it cannot change a float); then the session's
# constants, set once by ``rigid_theorem1_start`` (one array: a call per sample passes fewer words)
(AP_DZ1MAX, AP_REQ, AP_E3, AP_K1, AP_INV_VS, AP_DIFF_GAIN, AP_FAST, AP_DIST, AP_KS2, AP_T1_LAM, AP_T1_RATIO,
 AP_T1_FOUR, AP_LAM, AP_C1M1, AP_C2M2, AP_V0, AP_TOL) = range(17)
NAP = 17


@leaf
def rigid_theorem1_start(ap, k1, inv_vs, diff_gain, fast_N, delta_N, ks2, t1_lam, t1_ratio, t1_four, ap_lam,
                         ap_c1m1, ap_c2m2, ap_v0, tol):
    ap[AP_DZ1MAX] = 0.0
    ap[AP_REQ] = 0.0
    ap[AP_E3] = 1.0
    ap[AP_K1] = k1
    ap[AP_INV_VS] = inv_vs
    ap[AP_DIFF_GAIN] = diff_gain
    ap[AP_FAST] = fast_N
    ap[AP_DIST] = delta_N
    ap[AP_KS2] = ks2
    ap[AP_T1_LAM] = t1_lam
    ap[AP_T1_RATIO] = t1_ratio
    ap[AP_T1_FOUR] = t1_four
    ap[AP_LAM] = ap_lam
    ap[AP_C1M1] = ap_c1m1
    ap[AP_C2M2] = ap_c2m2
    ap[AP_V0] = ap_v0
    ap[AP_TOL] = tol


@leaf
def rigid_theorem1_sample(t1, ap, k, t, z1, z2, vd, ad, sf_vd, comp, shape, lo, hi):
    """One sample of the rigid (n = 2) Theorem 1 checks, run by the hand kernel and by the
    derived design's loop on the rigid motor: h(t) of control.robust.lumped_uncertainty_N from
    the sample's z1, z2 and the compensation form, the run-time check of
    control/theorem1_step.py with h_max so far, and the a priori check of (29) with V(0) and
    the state region of control/apriori_rigid.py (``ap``: AP_*)."""
    k1, inv_vs, ks2 = ap[AP_K1], ap[AP_INV_VS], ap[AP_KS2]
    az1, az2 = abs(z1), abs(z2)
    dzr = z2 - k1 * z1
    r0, r1 = inertia_row_and_velocity_compiled(comp, k1, ad, vd, dzr)
    if comp == STATE:          # r1 = x1d' + dzr; Sf(x1d') and Sf(x1d' + dzr) are not used
        sf_r = smooth_sign(shape, r1, inv_vs)
        sf_x = sf_r
    else:                      # r1 = x1d'
        sf_r = sf_vd
        sf_x = smooth_sign(shape, vd + dzr, inv_vs)
    hk = lumped_uncertainty_compiled(comp, r0, r1, sf_r, dzr, sf_vd, sf_x, lo, hi, ap[AP_DIFF_GAIN], ap[AP_FAST],
                                     ap[AP_DIST])
    if ks2 > 0.0:
        run_time_check_compiled(t1, t, az1, az2, hk, ap[AP_T1_LAM], k1, ap[AP_T1_RATIO], ap[AP_T1_FOUR], float(k))
    elif hk > t1[R_H_MAX]:
        t1[R_H_MAX] = hk
    adz = abs(dzr)
    if adz > ap[AP_DZ1MAX]:
        ap[AP_DZ1MAX] = adz
    ap_lam, ap_v0, tol = ap[AP_LAM], ap[AP_V0], ap[AP_TOL]
    if ap_lam > 0.0:
        # (29): 0.5 (c1 m1 z1^2 + c2 m2 z2^2) <= exp(-lam t) V0 + eps_v / lam (1 - exp(-lam t))
        part = 0.5 * (ap[AP_C1M1] * z1 * z1 + ap[AP_C2M2] * z2 * z2)
        if k == 0:
            if part > ap_v0 * tol:          # the run did not start where the bound assumes
                ap[AP_REQ] = math.inf
        else:
            e3 = ap[AP_E3]
            if e3 != 0.0:
                e3 = math.exp(-ap_lam * t)
                # with V0 = 0, e3 enters only as 1 - e3, which is 1.0 exactly once
                # e3 < 2^-54: holding it at 0.0 from there gives the same floats
                if ap_v0 == 0.0 and e3 < 1e-17:
                    e3 = 0.0
                ap[AP_E3] = e3
            need = (part / tol - e3 * ap_v0) / (1.0 - e3)
            if need > ap[AP_REQ]:
                ap[AP_REQ] = need
