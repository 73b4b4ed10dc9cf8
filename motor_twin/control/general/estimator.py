"""Section 3.3 built from the declaration: filtered regressor (32)-(34), prediction error (39),
gradient (41) or least squares (42)-(44), through the rate-limited projection (5).

Force form of (32): each channel with unknowns gives one row of a static model,

    r_i = m_i x_i' - b_i x_{i+1} - f0_i - phi_i' theta = 0   ->   F_i' theta_b = y_i

with F_i = d r_i / d theta_b (eq. 33, derived symbolically) and y_i the known part. Both
sides pass through the same stable filter H (the filters 34: H = two cascaded first-order
low-passes, i.e. A = -a I twice), so F_f' theta_b = y_f holds between filtered signals and

    eps_i = F_f,i' theta_hat - y_f,i                                   (39), (40)

Derivatives are never formed by continuous formulas (trap 2). Each row is a weighted mean
of its channel equation over [t_{k-2}, t_k] (centred on t_{k-1}), with the weight that
makes the derivative term exact for the data:

  * a ``difference`` channel (velocity from positions): the hat weight
    (Ts - |t - t_{k-1}|) / Ts^2, since (x_k - 2 x_{k-1} + x_{k-2}) / Ts^2 is exactly the
    hat mean of x''. Held inputs: the mean of the two applied over [t_{k-2}, t_{k-1}) and
    [t_{k-1}, t_k) (trap 3). This is control/estimator.py's MotorRegressor, to round-off.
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

The rates come from the declared model at the current estimates (compiled ``rates``);
an error in theta_hat enters only through the Ts^2 correction (about 3 % of it), so the
estimates converge to the fixed point theta_hat = theta. Velocity at the nodes: the central
difference at t_{k-1}, +/- Ts times the second difference at t_k, t_{k-2} (inside the
correction, so its error is O(Ts^3)). The regressor is affine in the current, so the mean
of the regressor is the regressor of the mean; for a state entering non-linearly the rule
is second order only.
"""

from __future__ import annotations

import math

from motor_twin.control.projection import adapt_step


class GeneralRegressor:
    """Filtered F_f (rows x p) and y_f (rows) at t_{k-1}, once per sample."""

    def __init__(self, compiled, period_s: float, filter_hz: float):
        d = compiled.derivation
        sys_ = d.parsed.system
        self._fn = compiled.regressor
        self._rates = compiled.rates
        self._ts = period_s
        self._n = sys_.n
        self._p = len(d.theta)
        self._rows = len(d.rows)
        self._sensor = [c.sensor for c in sys_.channels]
        self._gate = (sys_.gate_state - 1) if sys_.gate_state else None
        self._c = 1.0 - math.exp(-2.0 * math.pi * filter_hz * period_s)
        # The weight of each row (see the module docstring): hat for a differenced channel.
        self._hat_row = [sys_.channels[i].sensor == "difference" for i in d.rows]
        # Sampled states that enter a row: only they need the within-sample quadrature.
        used = set().union(*(e.free_symbols for e in (*(f for r in d.residual_F for f in r),
                                                      *d.residual_y)))
        self._quadrature = [j for j, xs in enumerate(d.x)
                            if self._sensor[j] != "difference" and xs in used]
        # Columns of F that can be non-zero; the others are skipped everywhere.
        self.supports = [[j for j, f in enumerate(row) if f != 0] for row in d.residual_F]
        self._live = [r * self._p + j for r, sup in enumerate(self.supports) for j in sup]
        nch = self._rows * self._p + self._rows + 1          # F, y, gate state
        self._live += list(range(self._rows * self._p, nch))
        self._s1 = [0.0] * nch
        self._s2 = [0.0] * nch
        self._hist = [[0.0, 0.0] for _ in range(self._n)]    # s_{k-1}, s_{k-2} per sampled state
        self._u1 = 0.0
        self._count = 0
        self.F = [[0.0] * self._p for _ in range(self._rows)]
        self.y = [0.0] * self._rows
        self.speed = 0.0

    @property
    def ready(self) -> bool:
        return self._count >= 3

    def _means(self, samples, u_prev, t_prev, theta):
        """Hat and uniform means over [t_{k-2}, t_k] of every state, and the derivatives."""
        ts, n = self._ts, self._n
        val, der, hat = [0.0] * n, [0.0] * n, [0.0] * n       # val: uniform mean
        acc = 0.0
        for j in range(n):
            if self._sensor[j] == "difference":
                s0, (s1, s2) = samples[j - 1], self._hist[j - 1]
                val[j] = hat[j] = (s0 - s2) / (2.0 * ts)
                acc = (s0 - 2.0 * s1 + s2) / (ts * ts)
                der[j] = acc
            else:
                s0, (s1, s2) = samples[j], self._hist[j]
                val[j] = 0.25 * (s2 + 2.0 * s1 + s0)           # trapezoids, corrected below
                hat[j] = 0.7 * s1 + 0.15 * (s0 + s2)
                der[j] = (s0 - s2) / (2.0 * ts)
        if self._quadrature:
            # Node states: sampled exactly; a differenced state from its central value.
            mid = [self._hist[j][0] if samples[j] is not None else val[j] for j in range(n)]
            ahead = [samples[j] if samples[j] is not None else val[j] + ts * der[j] for j in range(n)]
            back = [self._hist[j][1] if samples[j] is not None else val[j] - ts * der[j] for j in range(n)]
            u_left, u_right = self._u1, u_prev                # held over the two intervals
            left0 = self._rates(*back, *theta, u_left, t_prev - ts)     # s'(t_{k-2}+)
            left1 = self._rates(*mid, *theta, u_left, t_prev)           # s'(t_{k-1}-)
            right0 = self._rates(*mid, *theta, u_right, t_prev)         # s'(t_{k-1}+)
            right1 = self._rates(*ahead, *theta, u_right, t_prev + ts)  # s'(t_k-)
            for j in self._quadrature:
                val[j] += ts / 24.0 * (left0[j] - left1[j] + right0[j] - right1[j])
                hat[j] += ts * ((left0[j] - right1[j]) / 30.0 + (right0[j] - left1[j]) / 20.0)
        return val, der, hat

    def update(self, samples, u_prev: float, t_prev: float, theta) -> None:
        """samples[j] = value of sampled state j at t_k (None for difference states);
        u_prev = input applied over [t_{k-1}, t_k); t_prev = t_{k-1}; theta = theta_hat."""
        self._count += 1
        if self._count >= 3:
            val, der, hat = self._means(samples, u_prev, t_prev, theta)
            u = 0.5 * (self._u1 + u_prev)
            # Evaluate the compiled rows once per weight in use (the rigid motor: hat only).
            raw_hat = self._fn(*hat, *der, u, t_prev) if any(self._hat_row) else None
            raw_uni = None if raw_hat is not None and all(self._hat_row) else self._fn(*val, *der, u, t_prev)
            if raw_hat is None:
                raw = raw_uni
            elif raw_uni is None:
                raw = raw_hat
            else:                                             # each row from its own weight
                p, off = self._p, self._rows * self._p
                raw = raw_uni
                for r, is_hat in enumerate(self._hat_row):
                    if is_hat:
                        raw[r * p:(r + 1) * p] = raw_hat[r * p:(r + 1) * p]
                        raw[off + r] = raw_hat[off + r]
            raw.append(val[self._gate] if self._gate is not None else 1.0)
            c, s1_, s2_ = self._c, self._s1, self._s2
            if self._count == 3:              # start the filters at rest on the first value
                for i in self._live:
                    s1_[i] = s2_[i] = raw[i]
            else:
                for i in self._live:
                    s1_[i] += c * (raw[i] - s1_[i])
                    s2_[i] += c * (s1_[i] - s2_[i])
            p = self._p
            for r in range(self._rows):
                self.F[r] = s2_[r * p:(r + 1) * p]
            off = self._rows * p
            self.y = s2_[off:off + self._rows]
            self.speed = abs(s2_[-1])
        for j in range(self._n):
            if samples[j] is not None:
                h = self._hist[j]
                h[1], h[0] = h[0], samples[j]
        self._u1 = u_prev


class _Estimator:
    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed):
        self.theta = list(theta0)
        self.lo, self.hi = list(lo), list(hi)
        self.rate_limit = rate_limit
        self.dt = period_s
        self.min_speed = min_speed
        self.p = len(self.theta)
        self.eps = 0.0               # prediction error (39) of the first row
        self.eps_rows: list[float] = []
        self.adapting = False
        self.rate_limited = False
        self.excitation = 0.0        # running mean of ||Omega||_F^2
        self._exc_c = min(1.0, period_s / 0.2)

    def _errors(self, reg):
        th = self.theta
        e = []
        for row, yr, sup in zip(reg.F, reg.y, reg.supports):
            acc = 0.0
            for j in sup:
                acc += row[j] * th[j]
            e.append(acc - yr)
        self.eps_rows = e
        self.eps = e[0] if e else 0.0
        return e

    def _monitor(self, reg, fro2) -> bool:
        self.excitation += self._exc_c * (fro2 - self.excitation)
        self.adapting = reg.ready and reg.speed >= self.min_speed
        return self.adapting


def _fro2(F):
    acc = 0.0
    for row in F:
        for v in row:
            acc += v * v
    return acc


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
        self.resets = 0
        self.frozen = False

    def trace(self) -> float:
        g, acc = self.gamma, 0.0
        for i in range(self.p):
            acc += g[i][i]
        return acc

    def set_supports(self, supports) -> None:
        """Columns where each row of F can be non-zero (from the derivation).

        When the rows touch disjoint parameter sets (the motor: mechanical row, electrical
        row) a diagonal Gamma stays block diagonal under (42) -- g_r = Gamma phi_r lives in
        row r's block -- so only those blocks are computed; the result is the same numbers.
        """
        flat = [j for sup in supports for j in sup]
        if len(flat) == len(set(flat)):
            self._blocks = [list(sup) for sup in supports]

    _blocks = None

    def update(self, reg) -> None:
        eps = self._errors(reg)
        fro2 = _fro2(reg.F)
        if not self._monitor(reg, fro2):
            return
        dt, g, p = self.dt, self.gamma, self.p
        full = list(range(p))
        blocks = self._blocks or [full] * len(reg.F)
        gphis = []                                             # (block, Gamma phi_r on it)
        tr = 0.0
        for phi, blk in zip(reg.F, blocks):
            outer = blk if self._blocks else full
            gp = []
            for i in outer:
                gi = g[i]
                acc = 0.0
                for j in blk:
                    acc += gi[j] * phi[j]
                gp.append(acc)
            for a, i in zip(gp, outer):
                tr += phi[i] * a
            gphis.append((outer, gp))
        norm = 1.0 + dt * tr                                   # 1 + nu tr(Omega' Gamma Omega)
        zeta = [0.0] * p                                       # Gamma tau, tau of (43)
        for (outer, gp), e in zip(gphis, eps):
            s = -e / norm
            for a, i in zip(gp, outer):
                zeta[i] += a * s
        self.rate_limited, _ = adapt_step(self.theta, zeta, g, self.lo, self.hi, self.rate_limit, dt)  # (5)
        grow = 1.0 + self.alpha * dt
        self.frozen = self.trace() * grow > self.rho_max or self.rate_limited                    # (44)
        if self.frozen:
            return
        k = dt / norm
        if self._blocks:
            for outer, gp in gphis:
                for a, i in zip(gp, outer):
                    row = g[i]
                    ka = k * a
                    for b, j in zip(gp, outer):
                        row[j] = grow * (row[j] - ka * b)                                      # (42)
        else:
            for i in range(p):
                row = g[i]
                for j in range(p):
                    acc = row[j]
                    for _, gp in gphis:
                        acc -= k * gp[i] * gp[j]
                    row[j] = grow * acc                                                        # (42)
        self._trace_inv = (self._trace_inv + dt * fro2) / grow
        if 1.0 / self._trace_inv <= self.rho1:                 # covariance resetting at t_r
            for i in range(p):
                for j in range(p):
                    g[i][j] = self.rho0 if i == j else 0.0
            self._trace_inv = p / self.rho0
            self.resets += 1


class GeneralGradient(_Estimator):
    """Normalized gradient (41) through (5); Gamma constant diagonal."""

    kind = "gradient"

    def __init__(self, theta0, lo, hi, rate_limit, period_s, min_speed, gamma, nu=1.0):
        super().__init__(theta0, lo, hi, rate_limit, period_s, min_speed)
        self.gamma = [row[:] for row in gamma]
        self.nu = nu
        self.frozen = False
        self.resets = 0

    def trace(self) -> float:
        g, acc = self.gamma, 0.0
        for i in range(self.p):
            acc += g[i][i]
        return acc

    def update(self, reg) -> None:
        eps = self._errors(reg)
        fro2 = _fro2(reg.F)
        if not self._monitor(reg, fro2):
            return
        p, g = self.p, self.gamma
        scale = 1.0 / (1.0 + self.nu * fro2)
        tau = [0.0] * p
        for phi, e in zip(reg.F, eps):
            for i in range(p):
                tau[i] -= phi[i] * e * scale                                                  # (41)
        zeta = [sum(g[i][j] * tau[j] for j in range(p)) for i in range(p)]
        self.rate_limited, _ = adapt_step(self.theta, zeta, g, self.lo, self.hi, self.rate_limit, self.dt)
