"""The persistent-excitation condition (47) with a verdict: sliding windows, gated samples,
per-direction eigenvalues named by the parameters they load.

Theorem 2 asks for int_t^{t+T} Omega Omega' dtau >= kappa_p I for every t. Measured here:

* Omega is the estimator's filtered regressor phi_f = [a_f, v_f, Sf(v)_f, -1]
  (control/estimator.py) at the samples the estimator used -- its speed gate open
  (|v_f| >= controller.estimator.min_speed): below it nothing is learnt, and counting those
  samples (the dwells add rows [0, 0, ~0, -1]) would make the data look richer than it was.
* Its columns carry different units, so the matrix tested is the Gram of the regressor of
  theta / (theta_max - theta_min): G = D (int Omega Omega') D, D = diag(box widths), in N^2 s.
  x' G x is the prediction-error energy a parameter error of x box widths leaves in the
  window, so lambda_min(G) >= kappa_p says every such error of one box width is seen.
* Windows of length T (``controller.estimator.pe_window_s``) start every T / 10 over the
  whole run (not aligned to the trajectory); every window of length T contains one of them
  shortened by T / 10 at most, so the minimum over them is the condition's to that step.
* Each eigenvector of the worst window's G is a parameter direction; it is named by the
  parameters that carry its force: parameter j carries |x_j| sqrt(G_jj) of it, and every
  parameter with at least a quarter of the largest share is named. A direction whose
  eigenvalue is below kappa_p is weak: the data does not tell those parameters apart.

The Gram sums are cumulative at a grid of one sample per hop (T / 10), fed in run order
(``SlidingExcitation.push``), so a day's run needs one window's worth of memory.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

HOPS_PER_WINDOW = 10
SHARE_NAMED = 0.25         # a parameter is named when it carries this much of a direction's largest share
PAIRS = [(i, j) for i in range(4) for j in range(i, 4)]


def layout(session) -> tuple[int, int]:
    """(samples per hop, hops per window) for the session's T and rate."""
    ts = session.period_s
    window = session.controller.estimator.pe_window_s
    hop = max(1, int(round(window / HOPS_PER_WINDOW / ts)))
    return hop, max(1, int(round(window / (hop * ts))))


def gram_matrix(v: np.ndarray) -> np.ndarray:
    """The symmetric p x p matrix of its upper triangle, row-major (p (p + 1) / 2 entries)."""
    p = int(round((math.sqrt(8 * len(v) + 1) - 1) / 2))
    g = np.empty((p, p))
    m = 0
    for i in range(p):
        for j in range(i, p):
            g[i, j] = g[j, i] = v[m]
            m += 1
    return g


def directions(g: np.ndarray, names) -> list[dict]:
    """Eigen-directions of a (scaled) Gram matrix, weakest first, each with the parameters
    that carry it."""
    ev, vec = np.linalg.eigh(g)
    scale = np.sqrt(np.clip(np.diag(g), 0.0, None))
    out = []
    for k in range(len(ev)):
        share = np.abs(vec[:, k]) * scale
        top = float(share.max())
        named = [names[j] for j in np.argsort(-share) if top > 0 and share[j] >= SHARE_NAMED * top]
        out.append({"eigenvalue": float(ev[k]), "parameters": named,
                    "vector": [float(x) for x in vec[:, k]]})
    return out


class SlidingExcitation:
    """Reduces the gated cumulative Gram sums at the hop grid to the verdict of (47)."""

    def __init__(self, session, names=("mass", "viscous", "coulomb", "offset")):
        c = session.controller
        lo, hi = c.bounds.as_lists(tuple(names))
        self.width = np.array([b - a for a, b in zip(lo, hi)])
        self.names = list(names)
        self.ts = session.period_s
        self.hop, self.hops = layout(session)
        self.kappa_p = c.estimator.kappa_p
        self._rows: deque = deque(maxlen=self.hops + 1)
        self._grid = 0
        self.windows = 0
        self.windows_exciting = 0
        self.kappa_min = math.inf
        self._worst = None            # (start sample, scaled Gram)
        self._gated_total = np.zeros(len(PAIRS))
        self._samples = 0
        self._next_grid = 0

    def add(self, products: np.ndarray, gate: np.ndarray) -> None:
        """The next samples of the run in order: phi_f phi_f' (n x 10, upper triangle as
        ``PAIRS``) and the estimator's gate at each; the grid's sums are pushed as they fill."""
        gcum = np.cumsum(np.vstack([self._gated_total[None, :], products * gate[:, None]]), axis=0)
        start, stop = self._samples, self._samples + len(products)
        while self._next_grid < stop:
            self.push(gcum[self._next_grid - start])
            self._next_grid += self.hop
        self._gated_total, self._samples = gcum[-1], stop

    def finish(self) -> None:
        """The end of the run: its last grid point, when the run ends on one."""
        if self._next_grid == self._samples:
            self.push(self._gated_total)
            self._next_grid += self.hop

    def push(self, cumulative: np.ndarray) -> None:
        """The gated sum of phi_f phi_f' (upper triangle) over samples [0, grid index * hop)."""
        self._rows.append(np.asarray(cumulative, dtype=float).copy())
        self._grid += 1
        if len(self._rows) < self.hops + 1:
            return
        g = gram_matrix(self._rows[-1] - self._rows[0]) * self.ts
        g = g * np.outer(self.width, self.width)
        lam = float(np.linalg.eigvalsh(g)[0])
        self.windows += 1
        if lam >= self.kappa_p:
            self.windows_exciting += 1
        if lam < self.kappa_min:
            self.kappa_min = lam
            self._worst = ((self._grid - 1 - self.hops) * self.hop, g)

    def push_grid(self, cumulative: np.ndarray) -> None:
        """``push`` of each row of ``cumulative`` in order, the windows' eigenvalues in one
        LAPACK call (the batch engine has every grid point of a run at once); each window gets
        the same operations, so the same floats and the same verdict, as through ``push``."""
        rows = np.asarray(cumulative, dtype=float)
        h = self.hops
        if self._grid or len(rows) <= h:
            for r in rows:
                self.push(r)
            return
        diff = rows[h:] - rows[:-h]
        g = np.empty((len(diff), len(self.width), len(self.width)))
        for m, (i, j) in enumerate(PAIRS):
            g[:, i, j] = g[:, j, i] = diff[:, m]
        g = g * self.ts
        g = g * np.outer(self.width, self.width)
        lam = np.linalg.eigvalsh(g)[:, 0]
        self._take_windows(rows, g, lam)

    def _take_windows(self, rows: np.ndarray, g: np.ndarray, lam: np.ndarray) -> None:
        """The state ``push`` leaves after every row of ``rows``, from the windows' scaled
        Gram matrices ``g`` and their smallest eigenvalues ``lam``."""
        h = self.hops
        if np.isnan(lam).any():                 # push's comparisons skip NaN; keep its order
            for r in rows:
                self.push(r)
            return
        self.windows += len(lam)
        self.windows_exciting += int(np.count_nonzero(lam >= self.kappa_p))
        w = int(np.argmin(lam))                 # the first of equal minima, as push keeps
        if lam[w] < self.kappa_min:
            self.kappa_min = float(lam[w])
            self._worst = (w * self.hop, g[w].copy())
        self._rows.extend(r.copy() for r in rows[-(h + 1):])
        self._grid = len(rows)

    @staticmethod
    def push_grids(slidings, grids) -> None:
        """``push_grid`` of each fresh SlidingExcitation with its grid (rows of cumulative
        sums), the windows of all that have the same number of grid points and hops in one
        LAPACK call; each window gets ``push_grid``'s operations, so the same floats."""
        groups: dict = {}
        for i, (sl, rows) in enumerate(zip(slidings, grids)):
            if sl._grid or len(rows) <= sl.hops or len(sl.width) != 4:
                sl.push_grid(rows)
            else:
                groups.setdefault((len(rows), sl.hops), []).append(i)
        for (_, h), idx in groups.items():
            rows = np.stack([np.asarray(grids[i], dtype=float) for i in idx])
            diff = rows[:, h:] - rows[:, :-h]
            g = np.empty(diff.shape[:2] + (4, 4))
            for m, (i, j) in enumerate(PAIRS):
                g[..., i, j] = g[..., j, i] = diff[..., m]
            g = g * np.array([slidings[i].ts for i in idx])[:, None, None, None]
            g = g * np.stack([np.outer(slidings[i].width, slidings[i].width) for i in idx])[:, None]
            lam = np.linalg.eigvalsh(g)[..., 0]
            for k, i in enumerate(idx):
                slidings[i]._take_windows(rows[k], g[k], lam[k])

    @property
    def worst_gram(self):
        """The scaled Gram matrix D (int Omega Omega') D of the least exciting window."""
        return None if self._worst is None else self._worst[1]

    def report(self) -> dict:
        out = {"window_s": self.hops * self.hop * self.ts, "window_step_s": self.hop * self.ts,
               "kappa_p": self.kappa_p, "windows": self.windows, "windows_exciting": self.windows_exciting,
               "kappa_min": self.kappa_min if self.windows else math.nan,
               "persistently_exciting": bool(self.windows and self.windows_exciting == self.windows),
               "weak_directions": [], "weakest_direction": None, "worst_window_start_s": None,
               "directions": []}
        if self._worst is None:
            out["note"] = "no complete window: the run is shorter than window_s"
            return out
        start, g = self._worst
        dirs = directions(g, self.names)
        out["worst_window_start_s"] = start * self.ts
        out["directions"] = dirs
        out["weakest_direction"] = dirs[0]["parameters"]
        out["weak_directions"] = [d["parameters"] for d in dirs if d["eigenvalue"] < self.kappa_p]
        return out
