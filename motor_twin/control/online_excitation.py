"""Which parameter directions the recent data excites, per cycle, inside the estimator.

The excitation condition (47) asks int_t^{t+T} Omega Omega' >= kappa_p I. Online, the
estimator keeps the same Gram matrix over an exponentially weighted window of time constant
T (``controller.estimator.pe_window_s``, the weights' integral is T, as a window of length T)
of the samples it actually used (its speed gate open), scaled by the bounds' widths as the
offline measure (control/persistent_excitation.py), so kappa_p means the same there and here:

    G(t) = sum over used samples s <= t of exp(-(t - s) / T) Ts D Omega_s Omega_s' D,   N^2 s.

Two figures come out of it, and the session records them per cycle:

* ``weak``: the number of eigenvalues of G below kappa_p, the directions the recent data does
  not inform. Counted without an eigen-solver: by Sylvester's law of inertia it is the number
  of negative pivots of the LDL' factorisation of G - kappa_p I.
* ``informed[j]`` = 1 / (G^-1)_jj: the prediction-error energy a one-box-width error of
  parameter j leaves in the window when the other parameters take the values that hide it
  best (the Schur complement); below kappa_p the estimate of j is no longer informed by data,
  even where the diagonal alone looks rich (collinear columns).

The update is ``control/online_excitation_step.py``'s step functions, which the batch kernel
runs compiled on its arrays (so a sweep's rows carry the same figures).

Cost in the loop: the p (p + 1) / 2 products of each used sample are summed (the rank-one
update); every ``hop`` samples (T / 5) the sums are folded into G with the decay, and the
two p x p factorisations run (about 0.1 ms for p = 4, once in 800 samples at 2 kHz: out of
the loop's p99).
"""

from __future__ import annotations

import math

from motor_twin.control.online_excitation_step import (
    negative_pivots, online_add4, online_fold_gram, online_since, schur_diagonal)

HOPS_PER_WINDOW = 5              # folds per window: rare enough to stay out of the loop's p99
# the keys of the sliding verdict over every parameter (OnlineExcitation.sliding) that a run's
# excitation section takes from it where no replay of the regressor exists (the general design)
VERDICT_KEYS = ("window_s", "window_step_s", "kappa_p", "windows", "windows_exciting", "kappa_min",
                "persistently_exciting", "weak_directions", "weakest_direction", "worst_window_start_s",
                "directions")


def hop_and_decay(period_s: float, window_s: float) -> tuple[int, float]:
    """(samples per fold, the weights' decay over one fold) for a window of time constant
    ``window_s``: one place for the scalar monitor and the batch kernel's."""
    hop = max(1, int(round(window_s / HOPS_PER_WINDOW / period_s)))
    return hop, math.exp(-hop * period_s / window_s)


class OnlineExcitation:
    def __init__(self, widths, period_s: float, window_s: float, kappa_p: float, keep_grid: bool = False):
        p = len(widths)
        self.p = p
        self.widths = list(widths)
        self.ts = period_s
        self.kappa_p = kappa_p
        self.hop, self.decay = hop_and_decay(period_s, window_s)
        self.pairs = [(i, j) for i in range(p) for j in range(i, p)]
        self.sums = [0.0] * len(self.pairs)      # raw products of the used samples since the last fold
        self.gram = [[0.0] * p for _ in range(p)]
        self._work = [[0.0] * p for _ in range(p)]
        self.count = 0                            # samples of the current hop
        self.weak = p                             # no data yet: nothing informed
        self._inv = [[0.0] * p for _ in range(p)]
        self.informed = [0.0] * p                 # N^2 s per parameter (see the module docstring)
        self._since = [0.0] * p                   # since when informed[j] < kappa_p (NaN: informed)
        self.folds = 0
        # keep_grid: the cumulative raw sums at every fold, for the sliding-window verdict of
        # the report (control/persistent_excitation.py) where no replay of the regressor exists
        # (the general design: the electrical motor's seven parameters)
        self.grid = [[0.0] * len(self.pairs)] if keep_grid else None

    def tick(self) -> bool:
        """One sample went by (used or not: its products added before); every ``hop`` of
        them G is brought up to date. True when it was."""
        self.count += 1
        if self.count < self.hop:
            return False
        self.count = 0
        self.fold()
        return True

    def add4(self, p0: float, p1: float, p2: float, p3: float) -> None:
        """A used sample of the motor's regressor phi_f (p = 4)."""
        online_add4(self.sums, p0, p1, p2, p3)

    def add_rows(self, rows, supports) -> None:
        """A used sample of the general design: the sum over rows of F_r F_r' (rows x p)."""
        s, pairs = self.sums, self.pairs
        for row, sup in zip(rows, supports):
            for m, (i, j) in enumerate(pairs):
                if i in sup and j in sup:
                    s[m] += row[i] * row[j]

    def fold(self) -> None:
        """Bring G up to date with the sums of the hop just ended (decay, then add)."""
        if self.grid is not None:
            self.grid.append([a + b for a, b in zip(self.grid[-1], self.sums)])
        self.folds += 1
        online_fold_gram(self.gram, self.sums, self.widths, self.ts, self.decay)
        self.weak = negative_pivots(self.gram, self.kappa_p, self._work)
        schur_diagonal(self.gram, self._work, self._inv, self.informed)
        online_since(self.informed, self._since, self.kappa_p, self.folds * self.hop * self.ts)

    @property
    def uninformed_since_s(self) -> list:
        """Per parameter, since when (s into the session) informed[j] < kappa_p; None while informed."""
        return [None if math.isnan(v) else v for v in self._since]

    def sliding(self, session, names):
        """The sliding-window verdict of (47) over the kept grid: windows of T starting every
        T / 5 (the fold), every parameter in ``names``."""
        from motor_twin.control.persistent_excitation import SlidingExcitation

        sliding = SlidingExcitation(session, names)
        sliding.hop, sliding.hops = self.hop, HOPS_PER_WINDOW
        for row in self.grid:
            sliding.push(row)
        return sliding

    def report(self, names) -> dict:
        """The run report's ``excitation.online`` section: the state at the end of the run."""
        k = self.kappa_p
        return {"window_s": self.hop * HOPS_PER_WINDOW * self.ts, "kappa_p": k,
                "weak_directions": self.weak,
                "informed": dict(zip(names, self.informed)),
                "uninformed": [n for n, v in zip(names, self.informed) if v < k],
                "uninformed_since_s": dict(zip(names, self.uninformed_since_s))}
