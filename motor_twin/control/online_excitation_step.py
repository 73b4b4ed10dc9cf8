"""The online excitation monitor's update as step functions over arrays, written once.

``control/online_excitation.OnlineExcitation`` runs them on plain lists in the scalar loop;
the batch kernel runs their compiled forms (``batch/compiled_control.py``) on arrays. Like
``control/estimator_step.py`` they are in the subset of Python numba compiles and index their
arguments only by ``[i]`` and ``[i][j]``, so both paths do the same float operations in the
same order (the batch rows equal the scalar ones). What the figures mean is said in
``control/online_excitation.py``.

State (p parameters, p (p + 1) / 2 pairs i <= j in row-major order):

* ``sums`` (pairs): raw products of the used samples since the last fold;
* ``gram`` (p x p): the exponentially weighted, width-scaled Gram matrix G, N^2 s;
* ``informed`` (p): 1 / (G^-1)_jj after the last fold, N^2 s;
* ``since`` (p): the session time since which informed[j] < kappa_p, NaN while informed;
* ``work``, ``inv`` (p x p): scratch of the factorisations.

A fold, every hop samples, is ``online_fold_gram``, then ``negative_pivots`` (the weak count),
``schur_diagonal`` (``informed``), ``online_since``, in that order; each is a leaf (numba
compiles a function that calls no other Python function), and the callers chain them.
"""

from __future__ import annotations

import math


def online_add4(s, p0, p1, p2, p3):
    """A used sample of the motor's regressor phi_f (p = 4): its ten products added."""
    s[0] += p0 * p0
    s[1] += p0 * p1
    s[2] += p0 * p2
    s[3] += p0 * p3
    s[4] += p1 * p1
    s[5] += p1 * p2
    s[6] += p1 * p3
    s[7] += p2 * p2
    s[8] += p2 * p3
    s[9] += p3 * p3


def online_fold_gram(gram, sums, widths, ts, decay):
    """Bring G up to date with the sums of the hop just ended (decay, then add); clear the sums."""
    p = len(widths)
    m = 0
    for i in range(p):
        for j in range(i, p):
            v = decay * gram[i][j] + ts * widths[i] * widths[j] * sums[m]
            gram[i][j] = v
            gram[j][i] = v
            sums[m] = 0.0
            m += 1


def online_since(informed, since, kappa_p, now):
    """Per parameter: NaN while informed[j] >= kappa_p, else the session time ``now`` at which
    it first fell below (kept until it is informed again)."""
    for j in range(len(informed)):
        if informed[j] >= kappa_p:
            since[j] = math.nan
        elif math.isnan(since[j]):
            since[j] = now


def negative_pivots(g, shift, a):
    """The number of eigenvalues of g below ``shift``: negative pivots of LDL'(g - shift I)
    (Sylvester's law of inertia); a zero pivot counts as not above."""
    p = len(g)
    for i in range(p):
        for j in range(p):
            a[i][j] = g[i][j] - (shift if i == j else 0.0)
    count = 0
    for k in range(p):
        d = a[k][k]
        if d <= 0.0:
            count += 1
        if d == 0.0:
            d = -1e-300                      # a zero pivot: perturb, keep counting
        for i in range(k + 1, p):
            f = a[i][k] / d
            if f != 0.0:
                for j in range(k + 1, i + 1):
                    a[i][j] -= f * a[j][k]
        for i in range(k + 1, p):
            a[i][k] /= d
    return count


def schur_diagonal(g, a, inv, out):
    """out[j] = 1 / (g^-1)_jj for each j, by Gauss-Jordan inversion of g + eps I (g positive
    semi-definite; eps = 1e-12 of its largest diagonal entry keeps the pivots positive, so a
    direction the data does not separate comes out at eps, not as a division by zero)."""
    p = len(g)
    scale = g[0][0]
    for i in range(1, p):
        if g[i][i] > scale:
            scale = g[i][i]
    if not scale > 0.0:
        for j in range(p):
            out[j] = 0.0
        return
    eps = 1e-12 * scale
    for i in range(p):
        for j in range(p):
            a[i][j] = g[i][j]
            inv[i][j] = 1.0 if i == j else 0.0
        a[i][i] += eps
    for k in range(p):
        piv = a[k][k]
        if not piv > 0.0:                 # underflow of a long-decayed G: nothing informed
            for j in range(p):
                out[j] = 0.0
            return
        for j in range(p):
            a[k][j] /= piv
            inv[k][j] /= piv
        for i in range(p):
            if i != k:
                f = a[i][k]
                if f != 0.0:
                    for j in range(p):
                        a[i][j] -= f * a[k][j]
                        inv[i][j] -= f * inv[k][j]
    for j in range(p):
        out[j] = 1.0 / inv[j][j] if inv[j][j] > 0.0 else 0.0
