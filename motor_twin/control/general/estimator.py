"""Section 3.3 built from the declaration: filtered regressor (32)-(34), prediction error (39),
gradient (41) or least squares (42)-(44), through the rate-limited projection (5).

Force form of (32): each channel with unknowns gives one row of a static model,

    r_i = m_i x_i' - b_i x_{i+1} - f0_i - phi_i' theta = 0   ->   F_i' theta_b = y_i

with F_i = d r_i / d theta_b (eq. 33, derived symbolically) and y_i the known part. Both
sides pass through the same stable filter H (the filters 34: H = two cascaded first-order
low-passes, i.e. A = -a I twice), so F_f' theta_b = y_f holds between filtered signals and

    eps_i = F_f,i' theta_hat - y_f,i                                   (39), (40)

Derivatives are never formed by continuous formulas (they bias the mass). Each row is a weighted mean
of its channel equation over [t_{k-2}, t_k] (centred on t_{k-1}), with the weight that
makes the derivative term exact for the data:

  * a ``difference`` channel (velocity from positions): the hat weight
    (Ts - |t - t_{k-1}|) / Ts^2, since (x_k - 2 x_{k-1} + x_{k-2}) / Ts^2 is exactly the
    hat mean of x''. Held inputs: the mean of the two applied over [t_{k-2}, t_{k-1}) and
    [t_{k-1}, t_k), the forces the drive applied. This is control/estimator.py's MotorRegressor, to round-off.
  * a sampled channel (encoder, reported current): the uniform weight 1 / 2Ts, since
    (s_k - s_{k-2}) / 2Ts is exactly the mean of s'. Held inputs: the same two-input mean;
    the velocity: (x_k - x_{k-2}) / 2Ts, its exact mean.

What is left is the mean of a *sampled state* inside a row (the current in R i, and in
Kf i of the force row). It is not piecewise linear between samples: under a held voltage
it relaxes with L/R, comparable to Ts, so any rule on the samples alone is biased by
O((Ts R/L)^2) -- 2 % on L with trapezoids (about 0.5 % on M and R through the coupling),
the bias this replaces. The state is smooth inside each sample (the input is held), so
Hermite quadrature per interval with the one-sided model rates s'(t+), s'(t-) is exact for
cubics (error O(Ts^4)):

    uniform, one interval:  int s = Ts (s0 + s1) / 2 + Ts^2 (s0' - s1') / 12
    hat, one interval:      int (1 - t/Ts) s = Ts (7 s0 + 3 s1) / 20 + Ts^2 (s0' / 20 - s1' / 30)

The rates come from the declared model at the current estimates (sampled.py builds
and compiles these relations with the rows);
an error in theta_hat enters only through the Ts^2 correction (about 3 % of it), so the
estimates converge to the fixed point theta_hat = theta. Velocity at the nodes: the central
difference at t_{k-1}, +/- Ts times the second difference at t_k, t_{k-2} (inside the
correction, so its error is O(Ts^3)). The regressor is affine in the current, so the mean
of the regressor is the regressor of the mean; for a state entering non-linearly the rule
is second order only.
"""

from __future__ import annotations

import math

from motor_twin.control.estimator import EstimatorBase
from motor_twin.control.general.gradient import NAME as GRADIENT_NAME, gradient_source
from motor_twin.control.general.rls import compile_rls
from motor_twin.control.general.sampled import sampled_rows
from motor_twin.control.general.step import least_squares_frozen, least_squares_resetting, row_filter_step
from motor_twin.control.projection import adapt_step


class GeneralRegressor:
    """Filtered F_f (rows x p) and y_f (rows) at t_{k-1}, once per sample.

    The rows on the raw samples are one compiled call (sampled.py); here they are filtered.
    """

    def __init__(self, compiled, period_s: float, filter_hz: float):
        d = compiled.derivation
        rows = sampled_rows(compiled, period_s)
        self._fn = rows.fn
        self._sampled = rows.sampled
        self._p = len(d.theta)
        self._c = 1.0 - math.exp(-2.0 * math.pi * filter_hz * period_s)
        # Columns of F that can be non-zero; the others are skipped everywhere.
        self.supports = [[j for j, f in enumerate(row) if f != 0] for row in d.residual_F]
        self.entries = rows.entries                           # layout of ``values``
        self.values = [0.0] * (len(rows.entries) + 1)         # filtered entries, then the gate
        self._s1 = [0.0] * len(self.values)
        self._hist = [[0.0, 0.0] for _ in self._sampled]    # s_{k-1}, s_{k-2} per sampled state
        self._u1 = 0.0
        self._count = 0
        self._rows = len(d.rows)
        self.speed = 0.0

    @property
    def F(self) -> list[list[float]]:
        """Filtered F_f, rows x p (built on demand; the LS step reads ``values``)."""
        F = [[0.0] * self._p for _ in range(self._rows)]
        for (r, col), v in zip(self.entries, self.values):
            if col is not None:
                F[r][col] = v
        return F

    @property
    def y(self) -> list[float]:
        y = [0.0] * self._rows
        for (r, col), v in zip(self.entries, self.values):
            if col is None:
                y[r] = v
        return y

    @property
    def ready(self) -> bool:
        return self._count >= 3

    def update(self, samples, u_prev: float, t_prev: float, theta) -> None:
        """samples[j] = value of sampled state j at t_k (None for difference states);
        u_prev = input applied over [t_{k-1}, t_k); t_prev = t_{k-1}; theta = theta_hat."""
        self._count += 1
        hist = self._hist
        if self._count >= 3:
            args = []
            for j, h in zip(self._sampled, hist):
                args += (samples[j], h[0], h[1])
            raw = self._fn(*args, *theta, self._u1, u_prev, t_prev)
            # the filters start at rest on the first value
            self.speed = row_filter_step(raw, self._s1, self.values, self._count == 3, self._c)  # (34)
        for j, h in zip(self._sampled, hist):
            h[1] = h[0]
            h[0] = samples[j]
        self._u1 = u_prev


class _Estimator(EstimatorBase):
    """The shared estimator state, for p parameters and several rows."""

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.p = len(self.theta)
        self.eps_rows: list[float] = []   # prediction error (39) of every row; eps is row 0's

    def _monitor(self, reg, fro2) -> bool:
        self.excitation += self._exc_c * (fro2 - self.excitation)
        self.adapting = reg.ready and reg.speed >= self.min_speed
        online = self.online
        if online is not None:
            if self.adapting:
                online.add_rows(reg.F, reg.supports)
            if online.tick():
                self.weak_directions = online.weak
        return self.adapting


class GeneralLeastSquares(_Estimator):
    """Least squares (42)-(44) with nu = Ts; one joint Gamma over theta_b.

    The Euler step of (42) with nu = Ts is Gamma - Ts Gamma Omega Omega' Gamma / (1 + Ts tr),
    which stays positive definite (Cauchy-Schwarz) and for one row is exactly the recursive
    least squares update. For several rows, 1/(1 + Ts tr) I <= (I + Ts Omega' Gamma Omega)^-1,
    so Gamma_new >= (Gamma^-1 + Ts Omega Omega')^-1: propagating tr(Gamma^-1) with
    + Ts ||Omega||_F^2 over-estimates it, and the resetting test lambda_min >= 1/tr(Gamma^-1)
    stays conservative; the freeze of (44) uses lambda_max <= tr(Gamma).
    """

    kind = "least_squares"

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed, forgetting, rho0, rho1, rho_max):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.alpha = forgetting
        self.rho0, self.rho1, self.rho_max = rho0, rho1, rho_max
        p = self.p
        self.gamma = [[rho0 if i == j else 0.0 for j in range(p)] for i in range(p)]
        self._trace_inv = p / rho0

    def trace(self) -> float:
        return self._trace(self.gamma) if self._trace else sum(self.gamma[i][i] for i in range(self.p))

    _gain = _covariance = _trace = None
    rls_source = None        # the generated module of the step (rls.py), once the layout is known

    def set_supports(self, supports) -> None:
        """Columns where each row of F can be non-zero (from the derivation); the step is
        generated for them at the first update (rls.py).

        When the rows touch disjoint parameter sets (the motor: mechanical row, electrical
        row) a diagonal Gamma stays block diagonal under (42) -- g_r = Gamma phi_r lives in
        row r's block -- so only those blocks are computed; the result is the same numbers.
        """
        flat = [j for sup in supports for j in sup]
        blocks = len(flat) == len(set(flat))
        self._blocks = blocks

    _blocks = None

    def update(self, reg) -> None:
        if self._gain is None:                 # generated once, for the regressor's layout
            if self._blocks is None:
                self.set_supports(reg.supports)
            self._gain, self._covariance, self._trace, self.rls_source = compile_rls(self.p, reg.entries,
                                                                                     self._blocks)
        dt, g = self.dt, self.gamma
        eps, fro2, norm, zeta, q = self._gain(g, reg.values, self.theta, dt)      # (39), (43)
        self.eps_rows = eps
        self.eps = eps[0] if eps else 0.0
        if not self._monitor(reg, fro2):
            return
        self.rate_limited, _ = adapt_step(self.theta, zeta, g, self.lo, self.hi, self.rate_limit, dt)  # (5)
        grow = 1.0 + self.alpha * dt
        self.frozen = least_squares_frozen(self._trace(g), grow, self.rho_max, self.rate_limited)  # (44)
        if self.frozen:
            return
        self._covariance(g, q, dt / norm, grow)                                                # (42)
        self._trace_inv, reset = least_squares_resetting(g, self._trace_inv, fro2, dt, grow, self.rho0,
                                                         self.rho1)     # covariance resetting at t_r
        if reset:
            self.resets += 1


class GeneralGradient(_Estimator):
    """Normalized gradient (41) through (5); Gamma constant diagonal."""

    kind = "gradient"

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed, gamma, nu=1.0):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.gamma = [row[:] for row in gamma]
        self.nu = nu

    def trace(self) -> float:
        return sum(self.gamma[i][i] for i in range(self.p))

    _gain = None
    gradient_source = None   # the generated module of the step (gradient.py), once the layout is known

    def update(self, reg) -> None:
        if self._gain is None:                 # generated once, for the regressor's layout
            self.gradient_source = gradient_source(self.p, reg.entries)
            self._gain = self.gradient_source.load()[GRADIENT_NAME]
        eps, fro2, zeta = self._gain(self.gamma, reg.values, self.theta, self.nu)             # (39), (41)
        self.eps_rows = eps
        self.eps = eps[0] if eps else 0.0
        if not self._monitor(reg, fro2):
            return
        self.rate_limited, _ = adapt_step(self.theta, zeta, self.gamma, self.lo, self.hi, self.rate_limit,
                                          self.dt)                                              # (5)
