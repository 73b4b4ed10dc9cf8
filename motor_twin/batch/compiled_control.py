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

from numba import njit

from motor_twin.control.compensation import inertia_row_and_velocity, linear_difference_gain
from motor_twin.control.estimator_step import (
    filter_gain, gradient_gain, least_squares_covariance, least_squares_gain, prediction_error,
    regressor_differences, regressor_filter, regressor_reset)
from motor_twin.control.online_excitation_step import (
    negative_pivots, online_add4, online_fold_gram, online_since, schur_diagonal)
from motor_twin.control.law_step import (
    arc_step, darc_gain, pid_step, tracking_step)
from motor_twin.control.projection import adapt_into
from motor_twin.control.theorem1_step import (
    lumped_uncertainty, run_time_check, run_time_constants, run_time_start)
from motor_twin.control.trajectory_eval import KIND_PIECEWISE, piecewise_at, sinusoid_at
from motor_twin.plant.compile_cache import leaf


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
