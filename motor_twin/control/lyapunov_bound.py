"""The Lyapunov function of Theorem 1 and its bound in time, for every a priori bound
(control.robust's ``Theorem1``, the rigid and the order-n ones) that carries the weights
c_i, the inertias m_i, lambda_v and eps_v."""

from __future__ import annotations

import math


class LyapunovBound:
    """``V`` and its bound for a dataclass with ``weights``, ``inertia``, ``lambda_v`` and
    ``eps_v`` fields."""

    def V(self, z) -> float:
        """V = sum_i c_i m_i z_i^2 / 2, the function whose decay Theorem 1 bounds."""
        return 0.5 * sum(c * m * zi * zi for c, m, zi in zip(self.weights, self.inertia, z))

    def bound_V(self, t_s: float, v0: float) -> float:
        """The bound on V at ``t_s`` from V(0) = ``v0``: Yao's DIARC paper, eq. (31) integrated
        as for eq. (29); none (inf) where (28) does not hold (lambda_v <= 0)."""
        if self.lambda_v <= 0:
            return math.inf
        e = math.exp(-self.lambda_v * t_s)
        return e * v0 + self.eps_v / self.lambda_v * (1.0 - e)
