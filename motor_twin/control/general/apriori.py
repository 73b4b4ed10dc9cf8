"""Theorem 1 a priori for a derived design of any order: h over Omega and the state region.

The derived law (control/general/derive.py) with known input gains b_i gives, in force
form, for the true system m_i x_i' = b_i x_(i+1) + rest_i(x, theta) + Delta_i,

    m_i z_i' = b_i z_(i+1) - (k_is1 + k_is2) z_i - dc_hat_i + W_i
    W_i = [m_hat_i D_i - rest_i(x_c, theta_hat)] + rest_i(x, theta) + Delta_i - m_i alpha_(i-1)'

with m_hat_i D_i - rest_i(x_c, theta_hat) = b_i alpha_ia1 of (20) (D_i and x_c where the
session's compensation form puts them) and the true alpha_(i-1)' = d/dt alpha_(i-1) +
sum_l d alpha_(i-1)/d x_l x_l'(true) + d alpha_(i-1)/d theta_hat theta_hat' + sum_l
d alpha_(i-1)/d dc_hat_l dc_hat_l'. Nothing is linearised in theta: W_i is built as the
exact expression and bounded over

* the box Omega for the true theta and for theta_hat (P1), and theta_tilde = theta_hat -
  theta in [-(theta_max - theta_min), theta_max - theta_min] where W_i is affine in it
  (the inertia and the rest of each channel: the rewriting below keeps that dependence
  out of the interval arithmetic's independent copies);
* |Delta_l| <= delta_l in every channel (the lower channels' Delta enter through x_l'),
  |dc_hat_l| <= d_cM,l (21);
* the state region |z_l| <= Z_l, with x_1 = x_1d + z_1 and x_(l+1) = z_(l+1) + alpha_l;
* the desired trajectory in time segments (control/general/trajectory_enclosure.py): the
  range of each derivative of x_1d over a segment, exact on the pieces of a piecewise cubic
  (no segment straddles a jump of the jerk), from a proven slope bound for a faded sum of
  sines;

by interval arithmetic (control/general/interval.py: an enclosure of the range, so the
bound is a bound, if a loose one). To it are added |Delta_i| <= delta_i, d_ciM, and the
rate terms P3 leaves: ||theta_hat'|| <= theta_dot_M (sat, (4)), so |d alpha_(i-1)/d theta_hat
theta_hat'| <= theta_dot_M ||d alpha_(i-1)/d theta_hat|| with the gradient enclosed over the
same box, times m_i,max. The dc_hat_(i-1)' term is (28)'s coupling (in Q); the fast terms of
channels further down (|dc_hat_l'| <= gamma_dl |z_l|, the projection only stops it) are
counted in W_i.

(28)-(29) with V = 1/2 sum c_i m_i z_i^2 at the true m_i: lambda_v = 2 inf over the box of
lambda_min(D^-1/2 Q D^-1/2) (control/robust.py's Q), the least of its values at the corners
of the inertias' box (``_lambda_inf`` says why that is the inf).
V(0) <= 1/2 sum c_i m_i,max z_i(0)^2; |z_i| <= sqrt(2 Vbar / (c_i m_i,min)) with Vbar =
max(V(0), eps_v / lambda_v).

A payload change moves the mass inside its bounds at one instant. V is weighted by the true
inertias, so it jumps there: V+ = V- + c_i (m_i' - m_i) z_i^2 / 2 <= (m_i' / m_i) V- for the
mass channel i, and with both masses unknown in the box, m_i' / m_i <= m_i,max / m_i,min =:
rho. Between changes (28) holds with the same lambda_v (the inf over the box), so after the
change V(t) <= exp(-lambda_v (t - t_c)) rho Vbar + eps_v / lambda_v (1 - ...), and Vbar
becomes rho max(V(0), eps_v / lambda_v): the region and the bound carry the factor.

The state region is the bound's own: Z_(j+1) = the |z| the bound with h(Z_j) implies, from
Z_0 = 0. The interval enclosure is inclusion isotone, so the map is increasing and the
iteration climbs to the least fixed point when there is one; a region slightly above it is
invariant and the bound is a priori (as at n = 2: control/apriori_rigid.py). When none
closes, the region assumed is the one h(0) implies, and the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from motor_twin.control.general.interval import IntervalError, enclose, magnitude
from motor_twin.control.general.trajectory_enclosure import trajectory_enclosure
from motor_twin.control.lyapunov_bound import LyapunovBound

ITERATIONS = 200                 # fixed-point steps before the region is declared open
WEIGHTS = np.linspace(-4, 4, 81)  # log10 of the last channel's weight c_n tried


@dataclass
class OrderNApriori(LyapunovBound):
    """The a priori bound over Omega of one derived design (control.robust's Theorem1 fields
    and the state region)."""
    h: list
    eps_c: list
    weights: list
    inertia: list                 # m_i at the truth: V of the recorded errors
    lambda_v: float
    eps_v: float
    rate_terms: list
    stroke_m: float
    m_min: list = field(default_factory=list)
    m_max: list = field(default_factory=list)
    v0: float = 0.0
    region: list = field(default_factory=list)    # Z_i: |z_i| <= Z_i
    region_closes: bool = False
    over_omega: bool = True
    z1_bound_m: float = math.inf
    notes: list = field(default_factory=list)
    # a payload change at jump_at_s: the inertias after it (at the truth), and the factor
    # rho >= 1 by which V may jump there, over the box (1: no change)
    jump_at_s: float = math.inf
    inertia_after: list = field(default_factory=list)
    jump: float = 1.0


@dataclass
class _Lumped:
    """Per channel: W_i, the gradient of alpha_(i-1) in theta_hat, and the symbols."""
    w: list
    grad: list
    theta_true: list
    theta_tilde: list
    delta: list
    z: list


_LUMPED: dict = {}


def _lumped(d, compensation: str, gamma_d, k_is1, k_is2) -> _Lumped:
    key = (id(d), compensation, tuple(gamma_d), tuple(k_is1), tuple(k_is2))
    got = _LUMPED.get(key)
    if got is not None and got[0] is d:
        return got[1]
    ps = d.parsed
    n, th, x, t = ps.system.n, list(d.theta), list(d.x), ps.t
    truth = [sp.Symbol(f"true_{s.name}", real=True) for s in th]
    tilde = [sp.Symbol(f"tilde_{s.name}", real=True) for s in th]
    dl = [sp.Symbol(f"Delta_{i + 1}", real=True) for i in range(n)]
    zs = [sp.Symbol(f"zr_{i + 1}", real=True) for i in range(n)]
    to_true = dict(zip(th, truth))

    def d_dt(f):
        return sum((sp.diff(f, d.yd[j]) * d.yd[j + 1] for j in range(n)), sp.diff(f, t))

    def difference(expr, at):
        """expr(theta_hat) - expr(theta), then evaluated where ``at`` puts the states: as
        theta_tilde' d expr / d theta when affine in the explicit theta (no interval copy of
        theta against theta_hat), else the plain difference."""
        grads = [sp.diff(expr, p) for p in th]
        if all(not (g.free_symbols & set(th)) for g in grads):
            return sum((g.xreplace(at) * tt for g, tt in zip(grads, tilde)), sp.Integer(0))
        return expr.xreplace(at) - expr.xreplace(to_true).xreplace(at)

    w, grad, xdot_hat, rest_parts, m_tildes, m_hats = [], [], [], [], [], []
    for i, ch in enumerate(ps.channels):
        a_prev = d.yd[0] if i == 0 else d.alpha[i - 1]
        xdot_true = [d.rates[l].xreplace(to_true) + dl[l] / sp.sympify(ps.channels[l].inertia).xreplace(to_true)
                     for l in range(i)]
        dx = [sp.diff(a_prev, x[l]) for l in range(i)]
        d_hat_x = d_dt(a_prev) + sum((g * xd for g, xd in zip(dx, xdot_hat)), sp.Integer(0))
        at = {} if compensation == "state" else {x[l]: d.x_desired[l] for l in range(i + 1)}
        d_hat_c = d_hat_x.xreplace(at) if compensation == "desired" else d_hat_x
        inertia, rest = sp.sympify(ch.inertia), sp.sympify(ch.rest)
        m_true = inertia.xreplace(to_true)
        # m_hat D_c - m A = (m_hat - m) D_c + m [(D_c - D_x) + sum_l dalpha/dx_l (x_l'hat - x_l'true)]
        # x_l'hat - x_l'true = (-rest_part_l - Delta_l - m_tilde_l x_l'true) / m_hat_l: the
        # model's error in the terms it is made of, not as a difference of two wide intervals
        model_gap = sum((g * (-rp - dl[l] - mt * xt) / mh
                         for l, (g, rp, mt, mh, xt) in enumerate(zip(dx, rest_parts, m_tildes, m_hats, xdot_true))),
                        sp.Integer(0))
        m_tilde = difference(inertia, {})
        inertia_part = m_tilde * d_hat_c + m_true * ((d_hat_c - d_hat_x) + model_gap)
        # rest(x, theta) - rest(x_c, theta_hat)
        #   = [rest(x, theta) - rest(x_c, theta)] - (rest_c(theta_hat) - rest_c(theta))
        rest_true = rest.xreplace(to_true)
        rest_part = (rest_true - rest_true.xreplace(at)) - difference(rest, at)
        rest_parts.append(rest_part)
        m_tildes.append(m_tilde)
        m_hats.append(inertia)
        # the fast terms of channels below the coupled one: |dc_hat_l'| <= gamma_dl |z_l|
        fast = sum((-m_true * sp.diff(a_prev, d.dc[l]) * gamma_d[l] * zs[l]
                    for l in range(max(0, i - 1)) if gamma_d[l] > 0), sp.Integer(0))
        w.append(inertia_part + rest_part + fast)
        # the model x_i' the law's D_(i+1) uses: the rest where this form evaluates it (derive.py)
        nxt = x[i + 1] if i + 1 < n else ps.u
        xdot_hat.append((sp.sympify(ch.gain) * nxt + rest.xreplace(at)) / inertia)
        grad.append([sp.diff(a_prev, p) for p in th])
    # the states in the errors, x_1 = x_1d + z_1 and x_(l+1) = z_(l+1) + alpha_l, written
    # into the expressions so that x_l - alpha_(l-1) cancels to z_l exactly (as separate
    # intervals, x_1 and x_1d would each carry the trajectory's range over a segment)
    in_z = {x[0]: d.yd[0] + zs[0]}
    for l in range(1, n):
        in_z[x[l]] = zs[l] + d.alpha[l - 1].xreplace(in_z)
    # the gains and constants as numbers, expanded, so that terms equal but for their sign
    # cancel before the interval arithmetic sees them (x_2 - x_2d holds x_1d' twice)
    numbers = dict(ps.constants)
    numbers.update({s: sp.Float(v) for s, v in zip(d.k, k_is1)})
    numbers.update({s: sp.Float(v) for s, v in zip(d.ks, k_is2)})
    w = [sp.expand(wi.xreplace(in_z).xreplace(numbers)) for wi in w]
    grad = [[sp.expand(g.xreplace(in_z).xreplace(numbers)) for g in row] for row in grad]
    out = _Lumped(w, grad, truth, tilde, dl, zs)
    if len(_LUMPED) > 64:
        _LUMPED.clear()
    _LUMPED[key] = (d, out)
    return out


def _inertia_corners(d, lo, hi):
    """(m_i, b_i) at every corner of the box of the parameters the inertias carry, or None
    when an inertia is not affine in them (the corners would then not bound lambda)."""
    import itertools

    ps = d.parsed
    th = list(d.theta)
    m = [sp.sympify(ch.inertia).subs(ps.constants) for ch in ps.channels]
    b = [float(sp.sympify(ch.gain).subs(ps.constants)) for ch in ps.channels]
    used = sorted({s for e in m for s in e.free_symbols} & set(th), key=lambda s: s.name)
    if any(sp.diff(e, p, q) != 0 for e in m for p in used for q in used):
        return None
    corners = []
    for pick in itertools.product(*[(lo[th.index(s)], hi[th.index(s)]) for s in used]):
        at = dict(zip(used, pick))
        corners.append(([float(e.subs(at)) for e in m], b, {str(k): v for k, v in at.items()}))
    return corners


def _lambda_inf(corners, k_is1, gamma_d, c):
    """(2 inf over the box of lambda_min(D^-1/2 Q D^-1/2), exactly: Q - mu D is affine in the
    inertias, lambda_min of an affine matrix function is concave, so Q - mu D >= 0 on the box
    iff it is at every corner, and the inf is the least of the corners' values; and the corner where it is)."""
    n = len(c)
    worst, where = math.inf, None
    for m, b, at in corners:
        q = np.diag([c[i] * k_is1[i] for i in range(n)])
        for i in range(n - 1):
            q[i, i + 1] = q[i + 1, i] = -0.5 * (c[i] * b[i] + c[i + 1] * m[i + 1] * gamma_d[i] / b[i])
        dm = np.diag([1.0 / math.sqrt(c[i] * m[i]) for i in range(n)])
        lam = float(np.linalg.eigvalsh(dm @ q @ dm)[0])
        if lam < worst:
            worst, where = lam, at
    return 2.0 * worst, where


def order_n_apriori(compiled, compensation, theta_true, lo, hi, k_is1, k_is2, gamma_d, dc_max, delta,
                    trajectory, rate_limit, z0, sample_s: float = 1e-3, region=None,
                    end_s: float | None = None, payload=None) -> OrderNApriori:
    """The a priori bound over Omega (module docstring). ``z0``: |z_i(0)| the design assumes
    (from the initial estimates and the axis at rest); ``delta``: delta_i per channel;
    ``region``: |z_i| <= region_i assumed instead of the bound's own fixed point (h and the
    bound are then over that region, ``region_closes`` false); ``end_s``: the last instant
    the law reads the trajectory at (default: its duration); ``payload``: (t_c, the true
    parameters after the change) of a payload change within the run, or None."""
    d = compiled.derivation
    ps = d.parsed
    n, th = ps.system.n, list(d.theta)
    width = [b - a for a, b in zip(lo, hi)]
    traj = trajectory_enclosure(trajectory, n, sample_s, end_s)
    yd_lo, yd_hi, t_lo, t_hi, stroke = traj.lo, traj.hi, traj.t_lo, traj.t_hi, traj.stroke_m
    m_box = enclose([ch.inertia for ch in ps.channels], {s: (a, b) for s, a, b in zip(th, lo, hi)})
    m_min = [float(np.min(a)) for a, _ in m_box]
    m_max = [float(np.max(b)) for _, b in m_box]
    m_true = [float(ch.inertia.subs(dict(zip(th, theta_true)))) for ch in ps.channels]
    out = OrderNApriori([math.inf] * n, [math.inf] * n, [1.0] * n, m_true, -math.inf, math.inf,
                        [0.0] * n, stroke, m_min, m_max)
    if payload is not None:
        at_s, theta_after = payload
        m_after = [float(ch.inertia.subs(dict(zip(th, theta_after)))) for ch in ps.channels]
        moved = [i for i in range(n) if m_after[i] != m_true[i]]
        out.jump_at_s, out.inertia_after = float(at_s), m_after
        out.jump = max([m_max[i] / m_min[i] for i in moved] or [1.0])
        if moved:
            out.notes.append(f"a payload change at {at_s:g} s: V may jump there by up to "
                             f"m_max / m_min = {out.jump:.3g} (the box's inertia range), which the bound carries")
    else:
        out.inertia_after = list(m_true)
    if not traj.proven:
        out.notes.append("the desired trajectory is enclosed from samples (a margin that covers smooth "
                         "motion, not proven for this kind of trajectory)")
    if any(ch.gain.free_symbols & set(th) for ch in ps.channels):
        out.over_omega = False
        out.notes.append("an input gain is unknown: the over-Omega bound is built for known gains only")
        return out
    lumped = _lumped(d, compensation, gamma_d, k_is1, k_is2)

    corners = _inertia_corners(d, lo, hi)
    if corners is None:
        out.over_omega = False
        out.notes.append("an inertia is not affine in the parameters: (28) is not checked over the box")
        return out
    # the weights: the best inf-lambda over the box
    best = None
    for logr in (WEIGHTS if n >= 3 else [0.0]):
        c = [1.0] * n
        c[-1] = 10.0 ** logr if n >= 3 else 1.0
        lam, where = _lambda_inf(corners, k_is1, gamma_d, c)
        if best is None or lam > best[0]:
            best = (lam, c, where)
    lam, c, where = best
    out.weights, out.lambda_v = c, lam
    out.v0 = v0 = 0.5 * sum(ci * mi * zi * zi for ci, mi, zi in zip(c, m_max, z0))
    if lam <= 0:
        at = ", ".join(f"{k} = {v:g}" for k, v in where.items())
        out.notes.append(f"(28) does not hold for these gains over the box: it fails at the corner {at}")
        return out
    if any(ks <= 0 for ks, i in zip(k_is2, range(n)) if i > 0):
        out.notes.append("a channel has k_s2 = 0: no attenuation")
        return out

    env = {s: (float(v), float(v)) for s, v in ps.constants.items()}
    env.update({s: (float(v), float(v)) for s, v in zip(d.k, k_is1)})
    env.update({s: (float(v), float(v)) for s, v in zip(d.ks, k_is2)})
    env.update({s: (a, b) for s, a, b in zip(th, lo, hi)})
    env.update({s: (a, b) for s, a, b in zip(lumped.theta_true, lo, hi)})
    env.update({s: (-w, w) for s, w in zip(lumped.theta_tilde, width)})
    env.update({s: (-float(v), float(v)) for s, v in zip(lumped.delta, delta)})
    env.update({s: (-float(v), float(v)) for s, v in zip(d.dc, dc_max)})
    env.update({s: (yd_lo[:, j], yd_hi[:, j]) for j, s in enumerate(d.yd)})
    env[ps.t] = (t_lo, t_hi)

    def h_of(region):
        """(h_i, rate term_i) over |z| <= region, every segment."""
        box = dict(env)
        box.update({s: (-r, r) for s, r in zip(lumped.z, region)})
        hs, rates = [], []
        for i in range(n):
            # an identically zero term (channel 1: x' = v exactly) is 0, not its rounding slack
            top = 0.0 if lumped.w[i] == 0 else float(np.max(magnitude(enclose([lumped.w[i]], box)[0])))
            g = [magnitude(gj) for gj, e in zip(enclose(lumped.grad[i], box), lumped.grad[i]) if e != 0]
            rate = m_max[i] * rate_limit * float(np.max(np.sqrt(sum(gj ** 2 for gj in g)))) if g else 0.0
            rates.append(rate)
            hs.append(top + float(delta[i]) + float(dc_max[i]) + rate)
        return hs, rates

    def implied(hs):
        eps_c = [hi_ * hi_ / (4.0 * k_is2[i]) if hi_ > 0 else 0.0 for i, hi_ in enumerate(hs)]
        eps_v = sum(ci * e for ci, e in zip(c, eps_c))
        vbar = out.jump * max(v0, eps_v / lam)
        return eps_c, eps_v, vbar, [math.sqrt(2.0 * vbar / (ci * mi)) for ci, mi in zip(c, m_min)]

    try:
        if region is not None:
            hs, rates = h_of(list(region))
            eps_c, eps_v, vbar, _ = implied(hs)
            out.h, out.rate_terms, out.eps_c, out.eps_v, out.region = hs, rates, eps_c, eps_v, list(region)
            out.z1_bound_m = math.sqrt(2.0 * vbar / (c[0] * m_min[0]))
            out.notes.append("over the state region assumed")
            return out
        region, closes = [0.0] * n, False
        for _ in range(ITERATIONS):
            nxt = implied(h_of(region)[0])[3]
            if all(b <= a * (1.0 + 1e-9) for a, b in zip(region, nxt)):
                closes = True
                break
            region = nxt
            if region[0] > 1e3 * max(stroke, 1e-3) or not all(map(math.isfinite, region)):
                break
        if closes:
            region = [r * (1.0 + 1e-6) for r in region]
        else:
            region = implied(h_of([0.0] * n)[0])[3]
            out.notes.append("no state region closes: the bound is over the region assumed "
                             "(what h along the trajectory with z = 0 implies)")
        hs, rates = h_of(region)
    except IntervalError as exc:
        out.over_omega = False
        out.notes.append(f"no interval enclosure of h: {exc}")
        return out
    eps_c, eps_v, vbar, _ = implied(hs)
    out.h, out.rate_terms, out.eps_c, out.eps_v = hs, rates, eps_c, eps_v
    out.region, out.region_closes = region, closes
    out.z1_bound_m = math.sqrt(2.0 * vbar / (c[0] * m_min[0]))
    return out
