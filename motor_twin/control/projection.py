"""Rate-limited projection type adaptation law, paper eq. (3)-(5), for box bounds.

The parameter set Omega is the box lo <= theta <= hi (Assumption 1). On a face of the
box the outward unit normal is +/- e_i; at an edge or corner several faces are active and
eq. (3) is applied to all of them at once (projection in the Gamma metric onto the
tangent cone), which keeps property P2 (eq. 6). Plain Python floats: for p = 4 this is
several times faster than small numpy arrays.
"""

from __future__ import annotations

import math


def proj(theta: list[float], zeta: list[float], gamma: list[list[float]],
         lo: list[float], hi: list[float]) -> list[float]:
    """Proj_theta(zeta) of eq. (3), where zeta = Gamma tau.

    Returns zeta unchanged in the interior or when it points inward; otherwise removes
    the outward components along the active normals n in the Gamma metric:
    zeta - Gamma N (N' Gamma N)^-1 N' zeta.
    """
    active: list[int] = []
    for i, th in enumerate(theta):
        if (th >= hi[i] and zeta[i] > 0.0) or (th <= lo[i] and zeta[i] < 0.0):
            active.append(i)
    if not active:
        return zeta
    out = zeta
    # Removing one normal can turn another face's component outward; repeat until stable.
    while True:
        out = _remove_normals(zeta, gamma, active)
        more = [i for i, th in enumerate(theta) if i not in active and
                ((th >= hi[i] and out[i] > 1e-15) or (th <= lo[i] and out[i] < -1e-15))]
        if not more:
            return out
        active.extend(more)


def _remove_normals(zeta, gamma, active):
    # Solve (N' Gamma N) y = N' zeta, with N the unit vectors of the active faces.
    m = len(active)
    a = [[gamma[i][j] for j in active] for i in active]
    b = [zeta[i] for i in active]
    y = _solve(a, b, m)
    p = len(zeta)
    return [zeta[r] - sum(gamma[r][active[c]] * y[c] for c in range(m)) for r in range(p)]


def _solve(a, b, m):
    """Gaussian elimination for the small SPD system of active faces (m <= p)."""
    a = [row[:] + [b[i]] for i, row in enumerate(a)]
    for col in range(m):
        piv = a[col][col]
        for r in range(col + 1, m):
            f = a[r][col] / piv
            for c in range(col, m + 1):
                a[r][c] -= f * a[col][c]
    y = [0.0] * m
    for r in range(m - 1, -1, -1):
        s = a[r][m] - sum(a[r][c] * y[c] for c in range(r + 1, m))
        y[r] = s / a[r][r]
    return y


def sat(zeta: list[float], rate_limit: float) -> tuple[list[float], bool]:
    """sat_theta_M(zeta) of eq. (4): scale zeta so that ||zeta|| <= rate_limit.

    Returns the scaled vector and whether the limit was active.
    """
    norm2 = 0.0
    for z in zeta:
        norm2 += z * z
    if norm2 <= rate_limit * rate_limit:
        return zeta, False
    s0 = rate_limit / math.sqrt(norm2)
    return [s0 * z for z in zeta], True


def adapt_step(theta: list[float], zeta: list[float], gamma: list[list[float]],
               lo: list[float], hi: list[float], rate_limit: float, dt: float) -> tuple[bool, bool]:
    """One sample of eq. (5): theta += dt * sat(Proj(Gamma tau)), in place.

    ``zeta`` is Gamma tau. The final clip only removes the overshoot of the explicit
    discrete step past a face, so P1 (estimates stay in the box) holds at every sample.
    Returns (rate limit active, projection active).
    """
    z = proj(theta, zeta, gamma, lo, hi)
    projected = z is not zeta
    z, limited = sat(z, rate_limit)
    for i in range(len(theta)):
        v = theta[i] + dt * z[i]
        theta[i] = hi[i] if v > hi[i] else lo[i] if v < lo[i] else v
    return limited, projected
