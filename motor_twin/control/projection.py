"""Rate-limited projection type adaptation law, paper eq. (3)-(5), for box bounds.

The parameter set Omega is the box lo <= theta <= hi (Assumption 1). On a face of the
box the outward unit normal is +/- e_i; at an edge or corner several faces are active and
eq. (3) is applied to all of them at once (projection in the Gamma metric onto the
tangent cone), which keeps property P2 (eq. 6). Plain Python floats: for p = 4 this is
several times faster than small numpy arrays.
"""

from __future__ import annotations

import math
from itertools import combinations


def proj(theta: list[float], zeta: list[float], gamma: list[list[float]],
         lo: list[float], hi: list[float]) -> list[float]:
    """Proj_theta(zeta) of eq. (3), where zeta = Gamma tau.

    Returns zeta itself in the interior, or on the boundary when it points inward
    (n' zeta <= 0 for every face the estimate is on). Otherwise returns the projection of
    zeta, in the Gamma^-1 metric, onto the tangent cone of the box at theta:

        d = zeta - Gamma N y,   N = outward normals of the faces held,  y >= 0,

    which on a single face is exactly the second case of (3), and at an edge or corner
    is the form for which P2 (eq. 6) still holds. The faces held are found by checking
    the KKT conditions over subsets of the faces theta is on (at most 2^p, only when
    projection acts at all).
    """
    faces = []                                  # (index, outward sign)
    pushing = False
    for i, th in enumerate(theta):
        if th >= hi[i]:
            faces.append((i, 1.0))
            pushing = pushing or zeta[i] > 0.0
        elif th <= lo[i]:
            faces.append((i, -1.0))
            pushing = pushing or zeta[i] < 0.0
    if not pushing:
        return zeta
    m = len(faces)
    for size in range(1, m + 1):
        for held in combinations(range(m), size):
            d, y = _hold_faces(zeta, gamma, [faces[h] for h in held])
            if min(y) < -1e-12:
                continue                         # a face pulling inward must be released
            if all(sign * d[i] <= 1e-12 * (1.0 + abs(zeta[i]))
                   for j, (i, sign) in enumerate(faces) if j not in held):
                return d
    raise ArithmeticError("projection found no KKT point: Gamma is not positive definite")


def _hold_faces(zeta, gamma, held):
    """d = zeta - Gamma N y with N' d = 0 on the held faces; returns (d, y)."""
    idx = [i for i, _ in held]
    sg = [s for _, s in held]
    m = len(held)
    # (N' Gamma N) y = N' zeta, N = columns sign_i e_i
    a = [[sg[r] * sg[c] * gamma[idx[r]][idx[c]] for c in range(m)] for r in range(m)]
    b = [sg[r] * zeta[idx[r]] for r in range(m)]
    y = _solve(a, b, m)
    d = [zeta[r] - sum(gamma[r][idx[c]] * sg[c] * y[c] for c in range(m)) for r in range(len(zeta))]
    for i in idx:
        d[i] = 0.0                               # exactly on the face (no round-off creep)
    return d, y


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
