"""How much a session's final estimates can be trusted: a standard error per parameter and
whether the session excited it at all.

Standard error. For the least squares estimator (Yao's DIARC paper, eq. 42-43, discretised
as one RLS step per sample) Gamma^-1 grows by Ts phi_f phi_f' each sample, so Gamma is
(Ts sum phi_f phi_f')^-1 over the forgetting horizon, and the covariance of the estimate is
the prediction error's variance times Ts Gamma. The prediction error (39) is a filtered
signal, strongly correlated from sample to sample (the regressor filters of eq. 34), so its
*long-run* variance is used: the variance of sums over blocks of ``EPS_BLOCK`` consecutive
samples, divided by the block length (batch means). Only the second half of the run counts
(the estimate has converged there: the first seconds' large errors say nothing of the final
value), and only samples where the estimator adapted (its excitation gate open). The gradient
estimator and DARC have no covariance (their Gamma is a fixed gain): no standard error.

Identified. Persistent excitation, eq. (47), asks int_t^{t+T} phi phi' dtau >= kappa_p I.
Per parameter the question is narrower: does the window's data separate *this* parameter from
the others? It is asked of the desired trajectory's regressor [a_d, v_d, Sf(v_d), -1], taken
only where the estimator's gate is open (|v_d| >= min_speed): the measured regressor follows
it within the tracking error (micrometres), and the desired one has no quantisation noise,
which at low speed flips the measured Sf(v) and makes a one-way move look as if it separated
Coulomb friction from the offset. For the column-normalised Gram matrix C of a window, 1 / (C^-1)_ii is the share
of column i that the other columns do not explain (1 - R^2 of a regression of column i on
the others; 1: orthogonal, 0: collinear). A parameter is identified when that share reaches
``R_MIN`` in at least one window of ``WINDOW_S`` (hop ``HOP_S``) in the run: a run that only
moves one way never separates Coulomb friction from the offset (Sf(v) is then constant),
one at constant speed never the mass.

Both paths, the scalar loop (from its recording) and the batch kernel (from its running
sums), feed these functions the same quantities; the excitation test needs only the session.
"""

from __future__ import annotations

import math

import numpy as np

EPS_BLOCK = 256          # samples a block of the batch-means variance (>> the filters' memory)
WINDOW_S = 2.0           # sliding window of the per-parameter excitation test, s
HOP_S = 0.5              # step between windows, s
R_MIN = 0.05             # least share of a parameter's column not explained by the others
MECHANICAL = ("mass", "viscous", "coulomb", "offset")
# the electrical parameters are excited with the mechanical directions whose signals they
# multiply: L by di/dt (as the mass by the acceleration), Ke by the speed (as the viscous
# term), R by the current (any motion that needs force)
ELECTRICAL_LIKE = {"inductance": ("mass",), "back_emf": ("viscous",), "resistance": MECHANICAL}


def sliding_checkpoints(n: int, ts: float) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Sample indices where Gram sums are taken, and the windows as index pairs into them.
    A run shorter than one window is one window, the whole run."""
    length = max(1, int(round(WINDOW_S / ts)))
    hop = max(1, int(round(HOP_S / ts)))
    if n <= length:
        return np.array([0, n], dtype=np.int64), [(0, 1)]
    starts = np.arange(0, n - length + 1, hop, dtype=np.int64)
    checks = np.unique(np.concatenate([starts, starts + length]))
    index = {int(k): i for i, k in enumerate(checks)}
    return checks, [(index[int(a)], index[int(a + length)]) for a in starts]


def desired_regressor(session, trajectory, n: int) -> np.ndarray:
    """[a_d, v_d, Sf(v_d), -1] at each of n samples, zero where |v_d| < min_speed (the
    estimator's gate: it learns nothing there)."""
    ts = session.period_s
    rows = np.array([trajectory.at(k * ts)[1:3] for k in range(n)]).reshape(n, 2)
    v, a = rows[:, 0], rows[:, 1]
    scale = session.motor.friction_velocity
    sf = np.tanh(v / scale) if session.motor.friction_shape == "tanh" else (2.0 / math.pi) * np.arctan(v / scale)
    phi = np.stack([a, v, sf, -np.ones(n)], axis=1)
    phi[np.abs(v) < session.controller.estimator.min_speed] = 0.0
    return phi


_SHARES: dict = {}


def trajectory_shares(session, trajectory, n: int) -> np.ndarray:
    """The best unexplained share per mechanical parameter over sliding windows of the
    session's desired regressor (computed once per distinct trajectory and gate)."""
    m, e = session.motor, session.controller.estimator
    key = (session.trajectory, session.duration_s, session.rate_hz, n, e.min_speed, m.friction_shape,
           m.friction_velocity)
    if key not in _SHARES:
        if len(_SHARES) > 64:
            _SHARES.clear()
        if n < 3:
            _SHARES[key] = np.zeros(4)
        else:
            phi = desired_regressor(session, trajectory, n)
            checks, windows = sliding_checkpoints(n, session.period_s)
            terms = np.stack([phi[:, i] * phi[:, j] for i in range(4) for j in range(i, 4)], axis=1)
            cum = np.vstack([np.zeros((1, 10)), np.cumsum(terms, axis=0)])
            _SHARES[key] = excitation_shares(cum[np.minimum(checks, n)], windows)
    return _SHARES[key].copy()


def _gram(v) -> np.ndarray:
    g = np.empty((4, 4))
    m = 0
    for i in range(4):
        for j in range(i, 4):
            g[i, j] = g[j, i] = v[m]
            m += 1
    return g


def unexplained_share(gram: np.ndarray) -> np.ndarray:
    """1 / (C^-1)_ii of the column-normalised Gram matrix C, per column (0 for a column
    with no energy or one the others explain wholly)."""
    d = np.diag(gram)
    out = np.zeros(len(d))
    live = d > 1e-300
    if not live.any():
        return out
    s = np.sqrt(d[live])
    c = gram[np.ix_(live, live)] / np.outer(s, s)
    shares = np.empty(len(c))
    for i in range(len(c)):
        rest = [j for j in range(len(c)) if j != i]
        if not rest:
            shares[i] = 1.0
            continue
        ci = c[rest, i]
        # what the other columns explain of column i: c_i' C_rest^+ c_i (pinv: they may be collinear)
        shares[i] = 1.0 - float(ci @ np.linalg.pinv(c[np.ix_(rest, rest)], hermitian=True) @ ci)
    out[live] = np.clip(shares, 0.0, 1.0)
    return out


def excitation_shares(sums: np.ndarray, windows: list[tuple[int, int]]) -> np.ndarray:
    """The best unexplained share of each mechanical parameter over the windows (4 values);
    ``sums``: cumulative upper-triangle Gram sums at the checkpoints (10 per row)."""
    best = np.zeros(4)
    for a, b in windows:
        best = np.maximum(best, unexplained_share(_gram(sums[b] - sums[a])))
    return best


def identified_flags(names, shares: np.ndarray) -> list[bool]:
    """Per parameter name: excited in at least one window (electrical ones through the
    mechanical directions of ``ELECTRICAL_LIKE``)."""
    by_name = dict(zip(MECHANICAL, (bool(s >= R_MIN) for s in shares)))
    out = []
    for name in names:
        if name in by_name:
            out.append(by_name[name])
        else:
            out.append(any(by_name[m] for m in ELECTRICAL_LIKE.get(name, MECHANICAL)))
    return out


def share_of(names, shares: np.ndarray) -> list[float]:
    by_name = dict(zip(MECHANICAL, (float(s) for s in shares)))
    return [by_name.get(n, min(by_name[m] for m in ELECTRICAL_LIKE.get(n, MECHANICAL))) for n in names]


class EpsMoments:
    """Running sums of the prediction error for the batch-means variance (what the batch
    kernel accumulates as it runs; here from a recorded series)."""

    def __init__(self, count=0, total=0.0, squares=0.0, blocks=0, block_squares=0.0):
        self.count, self.total, self.squares = count, total, squares
        self.blocks, self.block_squares = blocks, block_squares

    @classmethod
    def of(cls, eps_settled: np.ndarray) -> "EpsMoments":
        return cls().add(eps_settled)

    def add(self, eps_settled) -> "EpsMoments":
        """Take the next settled samples in run order (a chunk of a long run): a block
        that a chunk leaves open is carried into the next."""
        e = np.concatenate([getattr(self, "_open", np.zeros(0)), np.asarray(eps_settled, dtype=float)])
        new = np.asarray(eps_settled, dtype=float)
        self.count += len(new)
        self.total += float(new.sum())
        self.squares += float((new * new).sum())
        m = len(e) // EPS_BLOCK
        if m:
            sums = e[:m * EPS_BLOCK].reshape(m, EPS_BLOCK).sum(axis=1)
            self.blocks += m
            self.block_squares += float((sums * sums).sum())
        self._open = e[m * EPS_BLOCK:]
        return self

    def long_run_variance(self) -> float:
        """Variance of the mean times the samples (N^2), at least the plain variance; NaN
        without samples."""
        if self.count < 2:
            return math.nan
        mean = self.total / self.count
        plain = max(0.0, self.squares / self.count - mean * mean)
        if self.blocks < 2:
            return plain
        batch = self.block_squares / (self.blocks * EPS_BLOCK) - EPS_BLOCK * mean * mean
        return max(plain, batch)


def standard_errors(gamma: np.ndarray | None, long_run_var: float, ts: float, p: int) -> list[float]:
    """sqrt(var_LR Ts Gamma_ii) per parameter; NaN where there is no covariance."""
    if gamma is None or not math.isfinite(long_run_var):
        return [math.nan] * p
    g = np.asarray(gamma, dtype=float)
    if g.shape != (p, p):
        return [math.nan] * p
    return [math.sqrt(max(0.0, long_run_var * ts * g[i, i])) for i in range(p)]
