"""Indirect parameter estimation of section 3.3, for the linear motor.

The motor is written in force form so the physical parameters enter linearly (the
"improved estimation model" of ref. [10]):

    u = M a + B v + Af Sf(v) - dn,      theta_b = [M, B, Af, dn],  phi = [a, v, Sf(v), -1]

Regressor filters (discrete counterpart of eq. 34): every channel -- a, v, Sf(v), -1 and
the applied force u -- passes through the *same* stable low-pass filter, so the relation
holds exactly between the filtered signals and the prediction error (39)

    eps = phi_f' theta_hat - u_f

is a static linear model (40). All channels are aligned on one instant, t_{k-1}: from
quantized positions x_k, x_{k-1}, x_{k-2} and the forces the drive actually applied over
[t_{k-2}, t_{k-1}) and [t_{k-1}, t_k) (reported by the drive, so limits and delay are
seen: the force just computed would bias B and Af by a few %). For a rigid body under a piecewise-constant
force the second difference of position equals the mean of the two forces over M
exactly, so no continuous-time approximation biases the mass.
"""

from __future__ import annotations

import math

from motor_twin.control.estimator_step import (
    C_FORCE, C_VELOCITY, FROZEN, NCHANNEL, RESET, filter_gain, gradient_gain, least_squares_covariance,
    least_squares_gain, prediction_error, regressor_differences, regressor_filter, regressor_new)
from motor_twin.control.online_excitation import OnlineExcitation
from motor_twin.control.online_excitation_step import online_add4
from motor_twin.control.projection import NO_KKT_MESSAGE, NO_KKT_POINT, RATE_LIMITED, adapt_into, scratch


class MotorRegressor:
    """Builds the filtered regressor phi_f and filtered force u_f once per sample
    (``control/estimator_step.py``'s filters, on plain lists)."""

    N_CHANNELS = NCHANNEL  # a, v, Sf(v), -1, u

    def __init__(self, period_s: float, filter_hz: float, smooth_sign):
        self._ts = period_s
        self._sf = smooth_sign
        # Two cascaded first-order sections: -40 dB/decade, enough to bury the
        # quantization noise of a second difference (which rises 40 dB/decade).
        self._c = filter_gain(period_s, filter_hz)
        self._hist, self._raw, self._s1, self._s2 = regressor_new()
        self.ready = False
        self.phi = self._s2[:4]        # filtered regressor at t_{k-1}
        self.force = 0.0               # filtered applied force at t_{k-1}
        self.speed = 0.0               # |filtered v|, for the excitation gate

    def update(self, x: float, force_prev: float) -> None:
        """x = position at t_k; force_prev = force applied over [t_{k-1}, t_k)."""
        hist, raw, s2 = self._hist, self._raw, self._s2
        ready, v = regressor_differences(hist, raw, x, self._ts)
        if ready:
            regressor_filter(hist, raw, self._s1, s2, True, self._sf(v), x, force_prev, self._c)
            self.ready = True
            self.phi = s2[:4]
            self.force = s2[C_FORCE]
            self.speed = abs(s2[C_VELOCITY])
        else:
            regressor_filter(hist, raw, self._s1, s2, False, 0.0, x, force_prev, self._c)


class EstimatorBase:
    """Shared state of the indirect estimators (here and in control.general)."""

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed):
        self.theta = list(theta0)
        self.lo, self.hi = list(lo), list(hi)
        self.rate_limit = rate_limit
        self.dt = period_s
        self.min_speed = min_speed
        self.eps = 0.0             # prediction error (39), N
        self.adapting = False      # excitation gate open this sample
        self.rate_limited = False
        self.excitation = 0.0      # running mean of ||phi_f||^2 (excitation monitor)
        self._exc_c = min(1.0, period_s / 0.2)
        self.gamma: list[list[float]] = []
        self.frozen = False        # Gamma held by the windup freeze (44)
        self.resets = 0            # covariance resets (42)
        self.online = None         # OnlineExcitation of the used samples (watch_excitation)
        self.weak_directions = math.nan

    def watch_excitation(self, widths, window_s: float, kappa_p: float, keep_grid: bool = False) -> None:
        """Keep the recent window's Gram matrix (47) of the samples this estimator uses
        (control/online_excitation.py); ``weak_directions`` is then its count per cycle."""
        self.online = OnlineExcitation(widths, self.dt, window_s, kappa_p, keep_grid)
        self.weak_directions = self.online.weak

    def trace(self) -> float:
        g = self.gamma
        return g[0][0] + g[1][1] + g[2][2] + g[3][3]

    def reset_covariance(self) -> None:
        """Gamma(t_r+) = rho0 I, eq. (42), in place (the recorder holds a reference)."""
        g, n = self.gamma, len(self.gamma)
        for i in range(n):
            row = g[i]
            for j in range(n):
                row[j] = self.rho0 if i == j else 0.0
        self._trace_inv = n / self.rho0
        self.resets += 1

    def prediction_error(self, reg: MotorRegressor) -> float:
        return prediction_error(reg.phi, self.theta, reg.force)                       # (39)

    def _monitor(self, reg: MotorRegressor) -> bool:
        phi = reg.phi
        n2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] + phi[3] * phi[3]
        self.excitation += self._exc_c * (n2 - self.excitation)
        # On-line excitation monitoring: below min_speed the Coulomb term is ill-defined
        # (quantized velocity flips Sf) and only the offset is excited; adapt nothing.
        self.adapting = reg.ready and reg.speed >= self.min_speed
        online = self.online
        if online is not None:
            # the monitor's own update (control/online_excitation_step.py, one copy of it for
            # this loop, the monitor's tests and the batch kernel), called on its sums directly
            if self.adapting:
                online_add4(online.sums, phi[0], phi[1], phi[2], phi[3])
            if online.tick():
                self.weak_directions = online.weak
        return self.adapting


class LeastSquaresEstimator(EstimatorBase):
    """Least squares with forgetting, resetting and windup freeze, eq. (42)-(44).

    Discretized with nu = Ts in the normalization of (42)/(43): the explicit step is then
    exactly the recursive least squares update, which keeps Gamma positive definite
    (nu = 0 can make an Euler step of (42) indefinite).
    Bounds: lambda_max(Gamma) <= trace(Gamma) is used for the freeze of (44), and
    lambda_min(Gamma) >= 1 / trace(Gamma^-1) for the reset of (42); trace(Gamma^-1) is
    propagated exactly by Sherman-Morrison. Both tests are conservative, so
    rho1 I <= Gamma <= rho_max I holds at every sample.
    """

    kind = "least_squares"

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed,
                 forgetting, rho0, rho1, rho_max):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.alpha = forgetting
        self.rho0, self.rho1, self.rho_max = rho0, rho1, rho_max
        p = len(self.theta)
        self.gamma = [[rho0 if i == j else 0.0 for j in range(p)] for i in range(p)]
        self._trace_inv = p / rho0
        self._zeta = [0.0] * p           # Gamma tau
        self._q = [0.0] * p              # Gamma phi_f
        self._scratch = scratch(p)       # the projection's (adapt_into), this estimator's own

    def update(self, reg: MotorRegressor) -> None:
        self.eps = eps = prediction_error(reg.phi, self.theta, reg.force)             # (39)
        if not self._monitor(reg):
            return
        theta, g, zeta, q, dt = self.theta, self.gamma, self._zeta, self._q, self.dt
        norm = least_squares_gain(g, reg.phi, eps, dt, q, zeta)                     # (43)
        combos, ncombo, d, a, fidx, fsg, hidx, hsg, y = self._scratch
        flags = adapt_into(theta, zeta, g, self.lo, self.hi, self.rate_limit, dt,
                           combos, ncombo, d, a, fidx, fsg, hidx, hsg, y)            # (5)
        if flags & NO_KKT_POINT:
            raise ArithmeticError(NO_KKT_MESSAGE)
        flags, self._trace_inv = least_squares_covariance(
            g, reg.phi, q, norm, dt, self.alpha, self.rho0, self.rho1, self.rho_max, flags,
            self._trace_inv)                                                          # (42), (44)
        self.rate_limited = bool(flags & RATE_LIMITED)
        self.frozen = bool(flags & FROZEN)
        if flags & RESET:
            self.resets += 1


class GradientEstimator(EstimatorBase):
    """Normalized gradient estimator, eq. (41), through the law (5)."""

    kind = "gradient"

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed, gamma, nu=1.0):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.gamma = [row[:] for row in gamma]
        self.nu = nu
        self._zeta = [0.0] * len(self.theta)        # Gamma tau
        self._scratch = scratch(len(self.theta))    # the projection's (adapt_into), this estimator's own

    def update(self, reg: MotorRegressor) -> None:
        self.eps = eps = prediction_error(reg.phi, self.theta, reg.force)             # (39)
        if not self._monitor(reg):
            return
        gradient_gain(self.gamma, reg.phi, eps, self.nu, self._zeta)                # (41)
        combos, ncombo, d, a, fidx, fsg, hidx, hsg, y = self._scratch
        flags = adapt_into(self.theta, self._zeta, self.gamma, self.lo, self.hi, self.rate_limit,
                           self.dt, combos, ncombo, d, a, fidx, fsg, hidx, hsg, y)   # (5)
        if flags & NO_KKT_POINT:
            raise ArithmeticError(NO_KKT_MESSAGE)
        self.rate_limited = bool(flags & RATE_LIMITED)


__all__ = ["MotorRegressor", "LeastSquaresEstimator", "GradientEstimator"]
