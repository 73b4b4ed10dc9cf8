"""The derived design's per-sample arithmetic besides its generated functions, as step functions.

What the generated module (codegen.py) does not hold because it does not depend on the
declaration: the fast terms (21), the two low-pass sections of the estimator's rows (34),
DARC's adaptation gain and the least-squares freeze and reset around the generated
covariance step (42), (44). Like ``control/estimator_step.py`` these are in the subset of Python
numba compiles and index their arguments only by ``[i]`` and ``[i][j]``: the scalar derived
controller runs them on plain lists, a compiled caller on arrays, the same operations in the
same order. The output ``out`` of a step law is laid out as derive.py's ``step_law`` returns
it: u, z_1..z_n, then (``step_law_w``) the rows w_1..w_n of p entries each.
"""

from __future__ import annotations


def fast_terms_step(dc, out, gamma_d, dc_max, dt, n):
    """dc_hat_i += Ts gamma_di z_i, kept in [-d_ciM, d_ciM]: one explicit step of Yao's DIARC
    paper eq. (21) per channel, in place; a channel with gamma_di = 0 keeps its dc_hat_i."""
    for i in range(n):
        g = gamma_d[i]
        if g != 0.0:
            v = dc[i] + dt * g * out[1 + i]
            m = dc_max[i]
            dc[i] = m if v > m else -m if v < -m else v


def row_filter_step(raw, s1, s2, first, c):
    """The estimator's rows (and the gate's mean, last) through the same two first-order
    sections of gain ``c``, eq. (34), in place; ``first`` starts both at rest on ``raw``.
    Returns the filtered gate value's magnitude (the speed adaptation is gated on)."""
    if first:
        for i in range(len(raw)):
            s1[i] = raw[i]
            s2[i] = raw[i]
    else:
        for i in range(len(raw)):
            a = s1[i] + c * (raw[i] - s1[i])
            s1[i] = a
            s2[i] = s2[i] + c * (a - s2[i])
    return abs(s2[len(raw) - 1])


def direct_gain(out, n, p, g, tau, zeta):
    """zeta = Gamma tau with tau = -sum_i w_i z_i, the direct design's adaptation law before
    the projection (5), into ``zeta`` (``tau`` is scratch of length p)."""
    for j in range(p):
        tau[j] = 0.0
    base = 1 + n
    for i in range(n):
        zi = out[1 + i]
        if zi != 0.0:
            row = base + i * p
            for j in range(p):
                tau[j] -= out[row + j] * zi
    for i in range(p):
        gi = g[i]
        acc = 0.0
        for j in range(p):
            acc += gi[j] * tau[j]
        zeta[i] = acc


def least_squares_frozen(trace_g, grow, rho_max, rate_limited):
    """Whether (44) holds Gamma this sample: at its upper bound (lambda_max <= tr(Gamma), grown
    by the forgetting factor) or while the rate limit is active."""
    return trace_g * grow > rho_max or rate_limited


def least_squares_resetting(g, trace_inv, fro2, dt, grow, rho0, rho1):
    """After the covariance step (42): tr(Gamma^-1) propagated with + Ts ||F||_F^2 (an
    over-estimate for several rows, so the test stays conservative) and, when 1 / tr(Gamma^-1)
    reaches rho1, Gamma reset to rho0 I in place. Returns (tr(Gamma^-1), whether it reset)."""
    trace_inv = (trace_inv + dt * fro2) / grow
    if 1.0 / trace_inv <= rho1:
        p = len(g)
        for i in range(p):
            row = g[i]
            for j in range(p):
                row[j] = rho0 if i == j else 0.0
        return p / rho0, True
    return trace_inv, False
