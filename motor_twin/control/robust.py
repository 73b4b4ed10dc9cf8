"""The robust performance condition (13)/(22) and the bound of Theorem 1: the one module.

Every ARC report carries a ``robust`` section computed here (``theorem1_report``). Two
methods, chosen by the order of the design:

* n = 2, the rigid motor (hand-written or derived law: the same law) -- a run-time bound
  from the recorded signals, below;
* any n, here the electrical motor (n = 3) -- the a priori bound (28)-(29) over Omega and
  the state region from the compiled design (``order_n_theorem1``), checked on the
  recorded errors.

n = 2. With the force-form error dynamics of the ARC designs,

    M z2' = -(k2 + ks2) z2 + w,    |w| <= h,
    w = -phi_c' theta_tilde - dc_tilde + Delta*   (parameter, fast-term and model errors)

the robust term satisfies z2 (-ks2 z2 + w) <= h^2 / (4 ks2) = eps_c: condition (22) with
attenuation eps_c for a constant k_s2. The mass M is unknown (M_min <= M <= M_max,
Assumption 1) and a payload change moves it inside that interval, so the bound is built
for any M(t) there: W = z2^2 obeys W' <= -(2 k2 / M)(W - eps_c / k2), and the comparison
function B' = -lambda (B - r) with

    lambda = 2 k2 / M_max,   r = (M_max / M_min) eps_c / k2

dominates it (at W = B >= eps_c / k2 the slowest decay is 2 k2 / M_max; below, the fastest
rise 2 k2 / M_min is what the factor M_max / M_min pays for). Hence (Comparison Lemma, as
for (29))

    z2(t)^2 <= exp(-lambda t) z2(0)^2 + r (1 - exp(-lambda t))

and, since z1' = -k1 z1 + z2, |z1| <= exp(-k1 t) |z1(0)| + sup|z2| / k1. With V = M z2^2 / 2
and lambda = 2 k2 / M_max the same comparison gives the factor M_max / M; M >= M_min makes it
the one above.

h is evaluated along the run from the configured bounds (Assumption 1) and the recorded
signals: |phi_c,i| times the width of theta_i's bound, the fast term's bound d_cM, the
difference between the compensation's regressor and the true model's, per form
(control/compensation.py: bounded, for the friction row, by 2 A_f,max), and the design's bound
delta on the uncertain nonlinearity (``controller.delta_N``; control/assumptions.py). The
check is of what the design assumed: a plant whose disturbance exceeds delta can leave the
bound while (28) holds, and the report gives the first sample outside and the margin
(1 - |z| / bound at the worst sample: negative when it was left). This is continuous-time
theory: sampling, delay and quantization are not in it, so the check is meaningful only
where the bound is not tight.

Both checks read the recorded signals as chunks (``theorem1_report_chunked``): a day's run
from the recorder's store, in two passes where a maximum is needed first (h_max, then the
signals against the bound it gives); a short run's whole-run arrays are the one chunk
(``theorem1_report``). Maxima over chunks are the run's maxima, so the two agree.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from motor_twin.control.assumptions import design_delta_N
from motor_twin.control.compensation import form_code, inertia_row_and_velocity, linear_difference_gain
from motor_twin.control.lyapunov_bound import LyapunovBound
from motor_twin.control.theorem1_order_n_step import (
    A_MARGIN, A_TOP, A_TRIP, K_EPS, K_JUMP_AT, K_LAM, K_RHO, K_V0, K_W1, K_W1_AFTER, K_W2, K_W2_AFTER, K_W3,
    K_W3_AFTER, K_Z1, K_Z2, K_Z3, NA, NK, Z3_CHANNEL, order_n_check, order_n_check_start)
from motor_twin.control.theorem1_step import (
    NRUN, R_H_MAX, R_MARGIN, R_STARTED, R_TRIP, R_Z1_0, R_Z2_0, lumped_uncertainty, run_time_bounds,
    run_time_check, run_time_constants, run_time_start)
from motor_twin.plant.smooth_sign import smooth_sign


def lumped_uncertainty_N(session, trajectory, t: np.ndarray, z1: np.ndarray, z2: np.ndarray,
                         fast_term: bool) -> np.ndarray:
    """h(t): a bound on |w| of the error dynamics at each recorded sample, in N
    (``theorem1_step.lumped_uncertainty`` over the samples, as the batch kernel runs it)."""
    c = session.controller
    lo, hi = c.bounds.as_lists()
    preview = c.preview_samples * session.period_s
    ff = np.array([trajectory.at(float(tk) + preview) for tk in t])
    vd, ad = ff[:, 1], ff[:, 2]
    dz1 = z2 - c.k1 * z1
    sf = np.vectorize(smooth_sign(session.motor.friction_shape, session.motor.friction_velocity))
    code = form_code(c.compensation)
    p0, v = inertia_row_and_velocity(code, c.k1, ad, vd, dz1)       # the rows phi_c of the law
    return lumped_uncertainty(code, p0, v, sf(v), dz1, sf(vd), sf(vd + dz1), lo, hi,
                              linear_difference_gain(code, c.k1, lo, hi), c.dc_max if fast_term else 0.0,
                              design_delta_N(session))


def whole_run(**columns):
    """Whole-run arrays as the one chunk of a chunked reduction (``chunks`` below)."""
    return lambda: iter([(0, columns)])


def theorem1_report(session, trajectory, t, z1, z2, fast_term: bool) -> dict:
    """The Theorem 1 section of a report from whole-run arrays: the one-chunk case of
    ``theorem1_report_chunked`` (so a run and a day's soak share every formula)."""
    return theorem1_report_chunked(session, trajectory, whole_run(t_s=t, z1_m=z1, z2_m_s=z2), fast_term)


def theorem1_report_chunked(session, trajectory, chunks, fast_term: bool) -> dict:
    """The Theorem 1 section of a report: the bound, next to what was measured.

    ``chunks()``: a new iterator, in run order, of (start row, {"t_s", "z1_m", "z2_m_s":
    values}) -- ``Recorder.chunks`` of a long run, or ``whole_run``. Each pass over the run
    calls it once; memory is one chunk whatever the run's length."""
    if session.motor.model == "electrical":
        report = _order_n_report(session, trajectory, chunks, fast_term)
        if report:
            report["theorem1"] = _summary(session, 3, report, report)
        return report
    report = _rigid_report(session, trajectory, chunks, fast_term)
    if report:
        # (28)-(29) a priori, from the configured bounds and gains, checked on the signals
        report["a_priori"] = _apriori_check(rigid_theorem1(session, trajectory, fast_term), chunks)
        report["theorem1"] = _summary(session, 2, report["a_priori"], report)
    return report


def _summary(session, order: int, a_priori: dict, run_time: dict) -> dict:
    """The ``theorem1`` section: whether the session is one the theorem covers
    (control/assumptions.py), the a priori bound on |z1|, and the run-time check's first
    sample outside its bound and margin (at n = 3 the check of V with z1, z2, z3 against the
    a priori bound, the same report as ``a_priori``)."""
    from motor_twin.control.assumptions import design_delta_N, theorem1_coverage

    covered, why = theorem1_coverage(session, order)
    return {
        "covered": covered,
        "not_covered_because": why,
        "delta_N": design_delta_N(session),
        "a_priori": {"bound_m": a_priori.get("bound_m", a_priori.get("z1_bound_m")),
                     "over_omega": a_priori.get("over_omega"),
                     "within_bound": a_priori.get("within_bound"),
                     "region_closes": a_priori.get("region_closes"),
                     "region_dz1_m_s": a_priori.get("region_dz1_m_s")},
        "run_time": {"tripped_at_s": run_time["tripped_at_s"], "margin": run_time["margin"],
                     "bound_m": run_time["z1_bound_m"], "within_bound": run_time["within_bound"]},
    }


def _errors(chunks):
    """(t, z1, z2) of each non-empty chunk, in run order."""
    for _, cols in chunks():
        if len(cols["t_s"]):
            yield cols["t_s"], cols["z1_m"], cols["z2_m_s"]


def _peak(maxima: list) -> float:
    """The maximum of per-chunk maxima: exactly the whole run's (NaN as np.max gives it)."""
    return float(np.max(maxima))


def _rigid_report(session, trajectory, chunks, fast_term: bool) -> dict:
    """n = 2: the attenuation bought by k_s2 and the resulting bounds (run-time h).

    The bound at sample k uses h_max over the samples up to k (valid: (22) needs h only on
    [0, t]), so one pass finds the first sample outside it and the margin; the bounds
    reported are the whole run's (h_max of the run), which dominate every sample's."""
    c = session.controller
    if c.ks2 <= 0:
        return {}
    lo, hi = c.bounds.as_lists()
    lam, ratio, four_ks2_k2 = run_time_constants(c.k2, c.ks2, lo, hi)
    acc = [0.0] * NRUN
    run_time_start(acc)
    z1_tops, z2_tops = [], []
    for t, z1, z2 in _errors(chunks):
        a1, a2 = np.abs(z1), np.abs(z2)
        h = lumped_uncertainty_N(session, trajectory, t, z1, z2, fast_term)
        for tk, a1k, a2k, hk in zip(np.asarray(t, dtype=float).tolist(), a1.tolist(), a2.tolist(), h.tolist()):
            run_time_check(acc, tk, a1k, a2k, hk, lam, c.k1, ratio, four_ks2_k2, tk)
        z1_tops.append(np.max(a1))
        z2_tops.append(np.max(a2))
    if acc[R_STARTED] == 0.0:
        return {}
    h_run, margin, trip = acc[R_H_MAX], acc[R_MARGIN], acc[R_TRIP]
    eps_c, z2_sup, z1_sup = run_time_bounds(h_run, acc[R_Z1_0], acc[R_Z2_0], c.k1, c.k2, c.ks2, ratio)
    return {
        "h_max_N": h_run,
        "eps_c_W": eps_c,                                           # (22): h^2 / (4 k_s2)
        "z2_bound_m_s": z2_sup,
        "z1_bound_m": z1_sup,
        "z2_max_m_s": _peak(z2_tops),
        "z1_max_m": _peak(z1_tops),
        "within_bound": trip < 0.0,
        "tripped_at_s": None if trip < 0.0 else trip,
        "margin": margin if math.isfinite(margin) else None,
        "mass_ratio": ratio,
    }


# ---- any n: the a priori bound (28)-(29) of a compiled design ----------------------------
# Robust gains and the guaranteed bound of Theorem 1 for a compiled design.
#
# (22): on the operating range the lumped term of step i is bounded by h_i, and with a
# constant k_is2, z_i [lumped - k_is2 z_i] <= h_i^2 / (4 k_is2) =: eps_ci (the attenuation
# reported; as for the hand-written n = 2 law). h_i is bounded a priori from the
# declaration: |w_i' theta_tilde| <= sum_j |w_ij| (theta_j,max - theta_j,min) (P1), plus
# d_ciM (21), plus delta_i (Assumption 2), with w_i the derived regressor of theta_tilde,
# evaluated along the desired trajectory at the true parameters (the operating range), plus
# the d alpha/d theta_hat theta_hat' terms bounded by P3 (``rate_limit``). That is the
# design's figure at the twin's truth (``theorem1``); the report's a priori bound is the one
# over Omega and the state region (``order_n_theorem1``, control/general/apriori.py), which
# also counts the compensation form's difference and the non-affine dependence on theta.
#
# (28)-(29) in force form: V = 1/2 sum c_i m_i z_i^2 with weights c_i > 0 (c = 1 is the
# paper's V_n; a weight on the current channel lets the coupling b_2 z_2 z_3 be dominated
# with realistic gains). Then V' <= -|z|' Q |z| + sum c_i eps_ci, with
# Q_ii = c_i k_is1 and Q_i,i+1 = -(c_i b_i + c_{i+1} m_{i+1} gamma_di / b_i) / 2 (the M_s of (28)),
# so V' <= -lambda_v V + eps_v with lambda_v = 2 lambda_min(D^-1/2 Q D^-1/2), D = diag(c_i m_i),
# and V(t) <= exp(-lambda_v t) V(0) + eps_v / lambda_v (1 - exp(-lambda_v t))     (29).


@dataclass
class Theorem1(LyapunovBound):
    h: list            # lumped-term bound per channel
    eps_c: list        # attenuation h^2 / (4 k_is2) per channel
    weights: list      # c_i
    inertia: list      # m_i used in V
    lambda_v: float    # 1/s; <= 0 means (28) does not hold for these gains
    eps_v: float
    rate_terms: list = None   # m_i theta_dot_M max|d alpha_(i-1) / d theta_hat| per channel (P3)
    stroke_m: float = math.nan   # the desired trajectory's range, to say when a bound says nothing


_H_CACHE: dict = {}
_MB_CACHE: dict = {}


def _inertia_and_gain(d):
    """theta -> (m_i, b_i) per channel, lambdified once per derivation (sympy's subs took
    ~7 ms a call, which thousands of sweep runs pay)."""
    fn = _MB_CACHE.get(id(d))
    if fn is None:
        import sympy as sp

        ps = d.parsed
        m = [sp.sympify(ch.inertia).subs(ps.constants) for ch in ps.channels]
        b = [sp.sympify(ch.gain).subs(ps.constants) for ch in ps.channels]
        fn = _MB_CACHE[id(d)] = (d, sp.lambdify(list(d.theta), [m, b], "math"))
    return fn[1]


def _lambda_min(a: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric matrix; 2 x 2 in closed form (no LAPACK call in
    every report: numpy's eigvalsh also releases objects of a caller's gc.freeze)."""
    if a.shape == (2, 2):
        p, q, r = float(a[0, 0]), float(a[0, 1]), float(a[1, 1])
        return 0.5 * (p + r) - math.hypot(0.5 * (p - r), q)
    return float(np.linalg.eigvalsh(a).min())


_GRAD_CACHE: dict = {}


def _alpha_gradients(d, k_is1, k_is2):
    """(x, theta_hat, dc_hat, yd, t) -> d alpha_i / d theta_hat for i = 1..n-1 (row-major),
    lambdified once per derivation and gains: the terms (22) must dominate at step i + 1,
    since the law does not compensate theta_hat' (the b_hat are among theta_hat here)."""
    key = (id(d), tuple(k_is1), tuple(k_is2))
    fn = _GRAD_CACHE.get(key)
    if fn is None:
        import sympy as sp

        from motor_twin.control.general.derive import lambdify

        ps = d.parsed
        ns = {sym.name: v for sym, v in ps.constants.items()}
        ns.update({sym.name: float(v) for sym, v in zip(d.k, k_is1)})
        ns.update({sym.name: float(v) for sym, v in zip(d.ks, k_is2)})
        grads = [sp.diff(a, th) for a in d.alpha[:-1] for th in d.theta]
        fn = lambdify([*d.x, *d.theta, *d.dc, *d.yd, ps.t], grads or [sp.Integer(0)], ns)
        if len(_GRAD_CACHE) > 256:
            _GRAD_CACHE.clear()
        _GRAD_CACHE[key] = fn = (d, fn)
    return fn[1]


def theorem1(compiled, theta_true, lo, hi, k_is1, k_is2, gamma_d, dc_max, delta, trajectory,
             duration_s, sample_s=1e-3, cache_key=None, rate_limit: float = 0.0) -> Theorem1:
    """``cache_key``: what the regressor bound h depends on besides the arguments that
    ``compiled`` fixes (the trajectory's config, bounds, truth where it enters); the walk
    along the trajectory is then done once per key (sweeps ask for it thousands of times).

    ``rate_limit``: theta_dot_M of (4). P3 bounds ||theta_hat'|| by it, so the terms
    d alpha_(i-1)/d theta_hat theta_hat' of (22) that the law leaves uncompensated add
    m_i theta_dot_M max_t ||d alpha_(i-1)/d theta_hat|| to h_i (the b_hat' terms included:
    the gains are among theta_hat). 0 leaves them out."""
    d = compiled.derivation
    ps = d.parsed
    n, p = ps.system.n, len(d.theta)
    width = [h - l for l, h in zip(lo, hi)]
    key = None if cache_key is None else (cache_key, tuple(lo), tuple(hi), duration_s, sample_s)
    grad = _alpha_gradients(d, k_is1, k_is2) if n > 2 else None
    if key is not None and key in _H_CACHE:
        h, g_max, stroke = _H_CACHE[key]
        h, g_max = list(h), list(g_max)
    else:
        h, g_max = [0.0] * n, [0.0] * n
        x_lo, x_hi = math.inf, -math.inf
        steps = max(2, int(duration_s / sample_s))
        for s in range(steps):
            t = s * sample_s
            yd = list(trajectory.at(t))[: n + 1]
            x_lo, x_hi = min(x_lo, yd[0]), max(x_hi, yd[0])
            xd = compiled.desired(*theta_true, *yd, t)
            w = compiled.weights(*xd, *theta_true, *yd, t)
            for i in range(n):
                acc = sum(abs(w[i * p + j]) * width[j] for j in range(p))
                h[i] = max(h[i], acc)
            if grad is not None:
                gr = grad(*xd, *theta_true, *([0.0] * n), *yd, t)
                for i in range(1, n):
                    row = gr[(i - 1) * p:i * p]
                    g_max[i] = max(g_max[i], math.sqrt(sum(v * v for v in row)))
        stroke = x_hi - x_lo
        if key is not None:
            if len(_H_CACHE) > 1024:
                _H_CACHE.clear()
            _H_CACHE[key] = (tuple(h), tuple(g_max), stroke)
    m_true = [float(v) for v in _inertia_and_gain(d)(*theta_true)[0]]
    rate_terms = [m_true[i] * rate_limit * g_max[i] for i in range(n)]
    h = [hi_ + dm + de + r for hi_, dm, de, r in zip(h, dc_max, delta, rate_terms)]
    eps_c = []
    for i in range(n):
        if h[i] > 0 and k_is2[i] <= 0:
            eps_c.append(math.inf)
        else:
            eps_c.append(h[i] * h[i] / (4.0 * k_is2[i]) if h[i] > 0 else 0.0)
    m, b = _inertia_and_gain(d)(*theta_true)
    m, b = [float(v) for v in m], [float(v) for v in b]
    best = None
    for logr in np.linspace(-4, 4, 161):          # weight of the last channel
        c = [1.0] * n
        if n >= 3:
            c[-1] = 10.0 ** logr
        q = np.diag([c[i] * k_is1[i] for i in range(n)])
        for i in range(n - 1):
            off = -0.5 * (c[i] * b[i] + c[i + 1] * m[i + 1] * gamma_d[i] / b[i])
            q[i, i + 1] = q[i + 1, i] = off
        dm = np.diag([1.0 / math.sqrt(c[i] * m[i]) for i in range(n)])
        lam = 2.0 * _lambda_min(dm @ q @ dm)
        eps_v = sum(ci * e for ci, e in zip(c, eps_c))
        if best is None or lam > best.lambda_v:
            best = Theorem1(h, eps_c, c, m, lam, eps_v, rate_terms, stroke)
        if n < 3:
            break
    return best


def _initial_errors(compiled, session, trajectory, theta0, z1_0, z2_0):
    """z(0) of the derived law: the twin starts at rest with zero current, dc_hat = 0.

    z1(0), z2(0) are the design's assumption; z3(0) is what the law makes of them at t = 0,
    from its inputs exactly as controller.GeneralDIARC forms them (x_j = x_jd(t_p) + e_j),
    before any signal is seen.
    """
    from motor_twin.control.general.build import gains   # general.build imports the controllers

    n = compiled.derivation.parsed.system.n
    k = gains(session)[0]
    preview_s = session.controller.preview_samples * session.period_s
    yd_p = list(trajectory.at(preview_s))[: n + 1]
    yd_0 = list(trajectory.at(0.0))[: n + 1]
    xd_p = compiled.desired(*theta0, *yd_p, preview_s)
    xd_0 = compiled.desired(*theta0, *yd_0, 0.0)
    x = [xd_p[0] + z1_0, xd_p[1] + (z2_0 - k[0] * z1_0)]          # z2 = D[e1] + k1 z1
    x += [xd_p[j] + (0.0 - xd_0[j]) for j in range(2, n)]          # reported states start at 0
    return compiled.law(*x, *theta0, *([0.0] * n), *yd_p, preview_s)[1:1 + n]


def rigid_theorem1(session, trajectory, fast_term: bool, sample_s: float = 1e-3):
    """(28)-(29) at n = 2 for the rigid motor, a priori: h over the box Omega and the state
    region the bound implies, for the session's compensation form, with V weighted by M_max
    so a payload change inside the box is covered (control/apriori_rigid.py). Its h along the
    desired trajectory is what ``theorem1`` computes from the derived design (tested equal)."""
    from motor_twin.control.apriori_rigid import rigid_apriori

    return rigid_apriori(session, trajectory, fast_term, sample_s)


def _apriori_check(th1, chunks) -> dict:
    """The (29) check of the rigid a priori bound (``RigidApriori``) on the recorded z1, z2
    (``chunks`` as for ``theorem1_report_chunked``), in one pass. V(0) is the design's
    assumption (the axis at rest where the trajectory starts), and the run must also stay
    inside the state region the bound was taken over (|z1'| = |z2 - k1 z1| <= E) and inside
    the |z1| bound."""
    report = {"lambda_v_1_s": th1.lambda_v, "eps_v_W": th1.eps_v, "h_max": list(th1.h),
              "eps_c": list(th1.eps_c), "weights": list(th1.weights)}
    c1m1, c2m2 = th1.weights[0] * th1.inertia[0], th1.weights[1] * th1.inertia[1]
    z1_tops, z2_tops, dz1_tops, within = [], [], [], True
    for t, z1, z2 in _errors(chunks):
        z1_tops.append(np.max(np.abs(z1)))
        z2_tops.append(np.max(np.abs(z2)))
        dz1_tops.append(np.max(np.abs(np.asarray(z2) - th1.k1 * np.asarray(z1))))
        if th1.lambda_v <= 0:
            continue
        e = np.exp(-th1.lambda_v * np.asarray(t))
        bound = e * th1.v0 + th1.eps_v / th1.lambda_v * (1.0 - e)        # (29)
        part = 0.5 * (c1m1 * np.asarray(z1) ** 2 + c2m2 * np.asarray(z2) ** 2)
        within = within and bool(np.all(part <= bound * (1 + 1e-9)))
    report |= {"z2_max_m_s": _peak(z2_tops), "z1_max_m": _peak(z1_tops),
               "over_omega": True, "bound_m": th1.z1_bound_m, "region_dz1_m_s": th1.region_m_s,
               "region_closes": th1.region_closes, "loop_gain": th1.loop_gain,
               "dz1_max_m_s": _peak(dz1_tops), "v0": th1.v0, "mass_ratio": th1.inertia[1] / th1.m_min,
               "compensation": th1.compensation, "notes": list(th1.notes)}
    if th1.lambda_v <= 0 or not math.isfinite(th1.eps_v):             # (28) fails: no bound
        return report | {"z1_bound_m": math.inf, "z2_bound_m_s": math.inf, "bound_m": math.inf,
                         "within_bound": False}
    within = (within and report["z1_max_m"] <= th1.z1_bound_m * (1 + 1e-9)
              and report["dz1_max_m_s"] <= th1.region_m_s * (1 + 1e-9))
    return report | {"z1_bound_m": th1.z1_bound_m, "z2_bound_m_s": th1.z2_bound_m_s, "within_bound": within}


def _design_inputs(session, fast_term: bool):
    """What (28)-(29) are computed from, for the derived design of the session's motor: the
    parameter names, the gains (k_is1, k_is2, gamma_d, dc_max), the bounds of Omega, the true
    parameters, the compiled design, its order n and the disturbance bound per channel."""
    from motor_twin.control.general.build import compiled_design, gains, parameter_names

    m, c = session.motor, session.controller
    names = parameter_names(session)
    k, ks, gd, dm = gains(session)
    if not fast_term:                     # IARC, DARC: no dc_hat, so neither (21) nor its bound
        gd, dm = [0.0] * len(gd), [0.0] * len(dm)
    lo, hi = c.bounds.as_lists(names)
    truth = list(m.true_parameters) + (list(m.true_electrical) if m.model == "electrical" else [])
    compiled = compiled_design(session, c.compensation)
    n = compiled.derivation.parsed.system.n
    delta = [0.0, design_delta_N(session)] + [0.0] * (n - 2)          # no voltage disturbance
    return names, k, ks, gd, dm, lo, hi, truth, compiled, n, delta


def a_priori_theorem1(session, trajectory, fast_term: bool) -> Theorem1:
    """(28)-(29) for the session's gains and bounds, from the derived design of its motor
    (n = 2 rigid, n = 3 electrical), before any signal is seen."""
    m, c = session.motor, session.controller
    names, k, ks, gd, dm, lo, hi, truth, compiled, n, delta = _design_inputs(session, fast_term)
    # At n = 2 the desired states and the regressor of theta_tilde along them do not involve
    # the true parameters (x_2d = x_1d'), so h is cached without them; at n >= 3 they enter.
    key = (session.trajectory, session.duration_s, m.model, tuple(k), tuple(ks),
           tuple(truth) if n > 2 else None, c.compensation)
    return theorem1(compiled, truth, lo, hi, k, ks, gd, dm, delta, trajectory, trajectory.duration_s,
                    cache_key=key, rate_limit=c.estimator.rate_limit)


def order_n_theorem1(session, trajectory, fast_term: bool, region=None):
    """(28)-(29) a priori over Omega and the state region for the derived design of the
    session's motor (control/general/apriori.py), for its compensation form, before any
    signal is seen. The design assumes the axis at rest where the trajectory starts: |z1(0)|
    <= one encoder increment, z2(0) = 0, and z3(0) what the law makes of that with the
    initial estimates and zero current. A payload change within the run enters as the jump
    of V it may cause (control/general/apriori.py). ``region``: the |z_i| assumed (default:
    the bound's own)."""
    from motor_twin.control.general.apriori import order_n_apriori

    c = session.controller
    names, k, ks, gd, dm, lo, hi, truth, compiled, n, delta = _design_inputs(session, fast_term)
    res = session.encoder.resolution
    starts = [_initial_errors(compiled, session, trajectory, c.initial.as_list(names), s * res, 0.0)
              for s in (-1.0, 1.0)]
    z0 = [max(abs(a), abs(b)) for a, b in zip(*starts)]
    # the law reads the trajectory up to the run's last sample plus the preview
    run_s = session.duration_s if session.duration_s is not None else trajectory.duration_s
    end_s = run_s + c.preview_samples * session.period_s
    pc = session.motor.payload_change
    payload = None
    if pc is not None and pc.at_s < run_s:
        after = list(truth)
        after[names.index("mass")] = pc.mass
        payload = (pc.at_s, tuple(after))
    # a sweep asks for the same design's bound many times: everything it depends on is the key
    key = (id(compiled), session.trajectory, session.duration_s, c.compensation, tuple(truth), tuple(lo),
           tuple(hi), tuple(k), tuple(ks), tuple(gd), tuple(dm), tuple(delta), c.estimator.rate_limit,
           tuple(z0), None if region is None else tuple(region), end_s, payload)
    got = _ORDER_N_CACHE.get(key)
    if got is not None and got[0] is compiled:
        return copy.deepcopy(got[1])
    out = order_n_apriori(compiled, c.compensation, truth, lo, hi, k, ks, gd, dm, delta, trajectory,
                          c.estimator.rate_limit, z0, region=region, end_s=end_s, payload=payload)
    if len(_ORDER_N_CACHE) > 256:
        _ORDER_N_CACHE.clear()
    _ORDER_N_CACHE[key] = (compiled, copy.deepcopy(out))
    return out


_ORDER_N_CACHE: dict = {}


def order_n_check_constants(th1) -> list:
    """The constants of control/theorem1_order_n_step.py's check from an a priori bound:
    lambda_v, eps_v, V(0), c_i m_i at the twin's inertias before and after a payload change,
    its instant and the factor V may jump by there at these inertias, the state region."""
    k = [0.0] * NK
    w = [c * m for c, m in zip(th1.weights, th1.inertia)] + [0.0] * 3
    after = th1.inertia_after or th1.inertia
    wa = [c * m for c, m in zip(th1.weights, after)] + [0.0] * 3
    rho = max([1.0] + [b / a for a, b in zip(th1.inertia, after) if a > 0])
    region = list(th1.region) + [math.inf] * 3 if th1.region else [math.inf] * 3
    k[K_LAM], k[K_EPS], k[K_V0] = th1.lambda_v, th1.eps_v, th1.v0
    k[K_W1], k[K_W2], k[K_W3] = w[:3]
    k[K_W1_AFTER], k[K_W2_AFTER], k[K_W3_AFTER] = wa[:3]
    k[K_JUMP_AT], k[K_RHO] = th1.jump_at_s, rho
    k[K_Z1], k[K_Z2], k[K_Z3] = region[:3]
    return k


def _order_n_report(session, trajectory, chunks, fast_term: bool) -> dict:
    """Any n (the electrical motor): (28)-(29) a priori over Omega, checked on the recorded
    z1, z2, z3 as the run goes (control/theorem1_order_n_step.py): V at the twin's inertias
    against the bound from the design's V(0), its jump at a payload change, and the state
    region the bound was taken over. A recording without z3 (``Z3_CHANNEL``) is checked on
    z1, z2's part of V, which V bounds from above, and the report says so.
    """
    if next(_errors(chunks), None) is None:
        return {}
    c = session.controller
    th1 = order_n_theorem1(session, trajectory, fast_term)
    k = order_n_check_constants(th1)
    acc = [0.0] * NA
    order_n_check_start(acc, k)
    z1_tops, z2_tops, z3_tops, z3_seen = [], [], [], True
    for _, cols in chunks():
        t = cols["t_s"]
        if not len(t):
            continue
        z1, z2 = cols["z1_m"], cols["z2_m_s"]
        z3 = cols.get(Z3_CHANNEL)
        if z3 is None:
            z3_seen = False
            z3 = np.zeros(len(t))
        z1_tops.append(np.max(np.abs(z1)))
        z2_tops.append(np.max(np.abs(z2)))
        z3_tops.append(np.max(np.abs(z3)))
        if th1.lambda_v > 0 and math.isfinite(th1.eps_v):
            for tk, a, b, e in zip(np.asarray(t, dtype=float).tolist(), np.asarray(z1, dtype=float).tolist(),
                                   np.asarray(z2, dtype=float).tolist(), np.asarray(z3, dtype=float).tolist()):
                order_n_check(acc, k, tk, a, b, e, tk)
    report = {"lambda_v_1_s": th1.lambda_v, "eps_v_W": th1.eps_v, "h_max": list(th1.h),
              "eps_c": list(th1.eps_c), "weights": list(th1.weights),
              "z1_max_m": _peak(z1_tops), "z2_max_m_s": _peak(z2_tops),
              "z3_max": _peak(z3_tops) if z3_seen else None}
    if th1.lambda_v <= 0 or not math.isfinite(th1.eps_v):             # (28) fails: no bound
        report |= {"z1_bound_m": math.inf, "z2_bound_m_s": math.inf, "z3_bound": math.inf,
                   "within_bound": False, "tripped_at_s": None, "margin": None}
    else:
        top = acc[A_TOP]
        trip = acc[A_TRIP]
        report |= {"z1_bound_m": float(np.sqrt(2.0 * top / k[K_W1])),
                   "z2_bound_m_s": float(np.sqrt(2.0 * top / k[K_W2])),
                   "z3_bound": float(np.sqrt(2.0 * top / k[K_W3])) if k[K_W3] > 0 else math.inf,
                   "within_bound": trip < 0.0, "tripped_at_s": None if trip < 0.0 else trip,
                   "margin": acc[A_MARGIN] if math.isfinite(acc[A_MARGIN]) else None}
    region = list(th1.region)
    # the rate-limited terms of P3 in h, shown rather than hidden; a bound as wide as the
    # motion itself guarantees nothing, and the report says so
    report["rate_terms"] = list(th1.rate_terms)
    report["rate_limit"] = c.estimator.rate_limit
    report["over_omega"] = th1.over_omega
    report["bound_m"] = th1.z1_bound_m if th1.lambda_v > 0 else math.inf
    report["region_z"] = region
    report["region_closes"] = th1.region_closes
    report["v0"] = th1.v0
    report["payload_jump"] = th1.jump
    report["compensation"] = c.compensation
    notes = list(th1.notes)
    if not z3_seen:
        notes.append("z3 is not in this recording: the run-time check is on z1, z2's part of V")
    if report["bound_m"] >= th1.stroke_m:
        notes.append(f"the z1 bound ({report['bound_m']:.3g} m) is at least the trajectory's stroke "
                     f"({th1.stroke_m:g} m): it says nothing")
    report["notes"] = notes
    return report
