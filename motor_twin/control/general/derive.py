"""The backstepping recursion of Lemma 2, derived once with sympy and compiled to plain math.

Step i (i = 1..n), with alpha_0 = x_1d(t) and x_{n+1} = u (eq. 27):

    z_i       = x_i - alpha_{i-1}
    D_i       = sum_{l<i} d alpha_{i-1}/d x_l * xdot_l  +  d alpha_{i-1}/d t          (computable
                part of alpha_{i-1}'; xdot_l = (b_l x_{l+1} + f0_l + phi_l' theta_hat) / m_l)
    alpha_ia1 = (m_i D_i - f0_i - phi_i' theta_hat) / b_i                             eq. (20), (16)
    alpha_ia2 = -dc_hat_i / b_i                                                        eq. (20)
    alpha_is  = -(k_is1 + k_is2) z_i / b_i   (b_i known)   or  -(k_is1 + k_is2) z_i   (b_i unknown)
    alpha_i   = alpha_ia1 + alpha_ia2 + alpha_is,    dc_hat_i' = Proj(gamma_di z_i)     eq. (21)

b_i and m_i are the estimates (theta_hat symbols) where unknown. The sum over l in D_i is
the paper's sum over d alpha/d x_l b_l x_{l+1} together with the phi_bar_i of (16):
-phi_bar_i' theta_hat = -phi_i' theta_hat + sum_l d alpha_{i-1}/d x_l phi_l' theta_hat.
d/dt acts on the desired trajectory: d/dt yd^(k) = yd^(k+1) (alpha_i uses yd..yd^(i),
so u needs derivatives up to order n), plus any explicit t in the regressors. The terms
d alpha/d theta_hat theta_hat', d alpha/d b_hat b_hat' and d alpha/d dc_hat dc_hat' are
NOT compensated (as in the paper): (22) makes k_is2 dominate them, and (28) accounts for
the dc_hat' one. The partials are exact (sympy.diff); nothing is derived in the loop.

Robust gains: k_is2 is a constant per channel; on the operating range the lumped term of
(22) is bounded by h_i (control/robust.py), and -k_is2 z_i^2 + h_i |z_i| <= h_i^2 / (4 k_is2), so
(22) holds with eps_ci = h_i^2 / (4 k_is2) -- the figure reported, as for n = 2.

Where the regressors are evaluated (``compensation``):
  "desired" -- Yao's desired compensation: phi_i, f0_i and the inertia row m_i D_i all at
      the desired states x_d (x_1d = yd, x_(j+1)d = alpha_j at z = 0, dc_hat = 0); at n = 2
      the regressor is [x1d'', x1d', Sf(x1d'), -1].
  "desired_velocity" -- phi_i and f0_i at x_d, the inertia row m_i D_i on the measured
      states (alpha_1' = x1d'' - k1 z1' at n = 2).
  "state" -- phi_i(x_bar_i, t), the paper's literal certainty-equivalence form.
The desired forms keep quantization noise of the differenced velocity out of steep terms
such as the friction Sf(x_2). The difference they leave in the error dynamics,
m_i (D_i(x) - D_i(x_d)) - (f_i(x) - f_i(x_d)), is not dominated by k_is1 for the friction row:
A_f Sf(v) has a slope of A_f / (1 mm/s) at reversals, far above the feedback gains; it is
bounded, by 2 A_f,max. Its linear part is bounded by its gain over Omega times the
velocity error. The n = 2 Theorem 1 bound counts both (control/compensation.py,
control/apriori_rigid.py); the hand-written n = 2 law is each form at n = 2.

Tool: sympy (exact partial derivatives of arbitrary declared expressions, common
subexpression elimination) and its Python code printer (``lambdify(modules="math", cse=True)``):
the generated function is straight-line Python over floats, no numpy per call (small sizes:
floats are several times faster than small numpy arrays), in the subset numba compiles
(codegen.py keeps the source). Constants (Kf, gains, friction scale) are module-level names
assigned exact float literals, so they enter as the same floats, not rounded printed digits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import sympy as sp

from motor_twin.config import COMPENSATION_FORMS
from motor_twin.control.general.codegen import DesignSource
from motor_twin.control.general.system import ParsedSystem, System, parse


@dataclass
class Derivation:
    """The symbolic result of Lemma 2 for one system (independent of gain values)."""
    parsed: ParsedSystem
    x: list
    theta: list
    dc: list
    yd: list
    k: list            # k_is1 symbols
    ks: list           # k_is2 symbols
    z: list            # z_i expressions
    alpha: list        # alpha_i expressions (alpha[-1] = u)
    x_desired: list    # desired states x_1d..x_nd
    w: list            # regressor of theta_tilde in step i (for the direct design / bounds)
    residual_F: list   # estimator: F rows (channels with unknowns) x p
    residual_y: list   # estimator: known part of each row
    rows: list         # channel index of each estimator row
    rates: list        # model x_i' = (b_i x_{i+1} + f0_i + phi_i' theta) / m_i (sampled.py's quadrature)
    seconds: float


def derive(system: System, compensation: str = "desired_velocity") -> Derivation:
    if compensation not in COMPENSATION_FORMS:
        raise ValueError(f"compensation: {compensation!r}; choose one of {', '.join(COMPENSATION_FORMS)}")
    t0 = time.perf_counter()
    ps = parse(system)
    n, x, th, t = system.n, ps.x, ps.theta, ps.t
    dc = [sp.Symbol(f"dc_hat_{i + 1}", real=True) for i in range(n)]
    yd = [sp.Symbol(f"yd_{k}", real=True) for k in range(n + 1)]
    k = [sp.Symbol(f"k_{i + 1}", positive=True) for i in range(n)]
    ks = [sp.Symbol(f"ks_{i + 1}", positive=True) for i in range(n)]

    def d_dt(f):
        """Derivative along the desired trajectory: d yd^(j)/dt = yd^(j+1), plus explicit t."""
        return sum((sp.diff(f, yd[j]) * yd[j + 1] for j in range(n)), sp.diff(f, t))

    alpha_prev = yd[0]                                   # alpha_0 = x_1d(t)
    x_des = [yd[0]]
    xdot = []                                            # model x_l' with estimates
    z, alpha, w = [], [], []
    for i, ch in enumerate(ps.channels):
        nxt = x[i + 1] if i + 1 < n else ps.u
        at = {} if compensation == "state" else {x[l]: x_des[l] for l in range(i + 1)}
        rest = ch.rest.xreplace(at)
        zi = x[i] - alpha_prev                                                     # Lemma 2
        d_i = d_dt(alpha_prev) + sum((sp.diff(alpha_prev, x[l]) * xdot[l] for l in range(i)),
                                     sp.Integer(0))                                # (16), (20)
        if compensation == "desired":
            d_i = d_i.xreplace(at)           # the inertia row on the desired states too
        a1 = (ch.inertia * d_i - rest) / ch.gain                                   # alpha_ia1 (20)
        a2 = -dc[i] / ch.gain                                                      # alpha_ia2 (20)
        known_gain = not (ch.gain.free_symbols & set(th))
        s = -(k[i] + ks[i]) * zi / (ch.gain if known_gain else 1)                  # alpha_is (20)
        ai = a1 + a2 + s
        # Regressor of theta_tilde in m_i z_i' (force form), incl. the tuning terms of (16)
        # and -b_tilde alpha_ia1 of (19) when b_i is unknown.
        wi = [sp.diff(ch.inertia * d_i - rest, p) - sp.diff(ch.gain, p) * a1 for p in th]
        xdot.append((ch.gain * nxt + rest) / ch.inertia)
        # Desired state of the next channel: alpha_i on the desired trajectory (z = 0, dc = 0).
        on_des = {x[l]: x_des[l] for l in range(i + 1)}
        on_des.update({d: 0 for d in dc})
        x_des.append((a1 + a2).subs(on_des))
        z.append(zi)
        alpha.append(ai)
        w.append(wi)
        alpha_prev = ai

    # Estimator of section 3.3 in force form: r_i = m_i x_i' - b_i x_{i+1} - f0_i - phi_i' theta = 0
    # with the true states; F = dr/dtheta (eq. 33), y = -r(theta = 0) (eq. 32, known part).
    xd_sym = [sp.Symbol(f"dot_{s.name}", real=True) for s in x]
    F, y, rows, rates = [], [], [], []
    for i, ch in enumerate(ps.channels):
        nxt = x[i + 1] if i + 1 < n else ps.u
        r = ch.inertia * xd_sym[i] - ch.gain * nxt - ch.rest
        rates.append((ch.gain * nxt + ch.rest) / ch.inertia)
        Fi = [sp.expand(sp.diff(r, p)) for p in th]
        if all(f == 0 for f in Fi):
            continue                                     # channel without unknowns: no row
        F.append(Fi)
        y.append(sp.expand(-r.subs({p: 0 for p in th})))
        rows.append(i)
    return Derivation(ps, x, th, dc, yd, k, ks, z, alpha, x_des[:n], w, F, y, rows, rates,
                      time.perf_counter() - t0)


def lambdify(args, exprs, namespace):
    """Straight-line float code: math module, CSE, constants from ``namespace``."""
    return sp.lambdify(args, exprs, modules=[dict(namespace), "math"], cse=True)


@dataclass
class CompiledDesign:
    """Fast numeric functions of one derivation with the gains bound.

    law(x_1..x_n, theta_1..theta_p, dc_1..dc_n, yd_0..yd_n, t) -> [u, z_1..z_n]
    desired(theta, yd_0..yd_n, t) -> [x_1d..x_nd]
    regressor(x_1..x_n, xdot_1..xdot_n, u, t) -> [F row-major (rows x p)..., y rows...]
    law_w(...) -> [u, z_1..z_n, w (n x p row-major)...] for the direct design.
    step_law(e_1..e_n, theta, dc, yd_0..yd_n, t_p[, yd_0..yd_n at t_k, t_k]) -> [u, z_1..z_n]
        the law on the controller's measurements (controller.py, step 2): x_j = x_jd(t_p) + e_j
        with e_j the measured error (encoder, differenced state) or, for a reported state,
        its measurement (then e_j = meas_j - x_jd(t_k)); the desired chain is inside, so
        one call per step. The arguments at t_k are present only with a reported state.
    step_law_w: the same with the w rows appended, for the direct design.

    Each is a function of the generated module ``source`` (codegen.py): the source numba
    compiles for the batch engine, exec'd here as plain Python.
    """
    derivation: Derivation
    law: object
    desired: object
    regressor: object
    law_w: object
    weights: object      # (x..., theta..., yd..., t) -> w only
    step_law: object
    step_law_w: object
    seconds: float       # compile time (the derivation time is derivation.seconds)
    source: DesignSource = None   # the generated module these functions are exec'd from (codegen.py)
    # sampling period -> the estimator's rows on the sampled data (sampled.py): generating them
    # takes sympy ~80 ms, and every controller of a sweep over one design at one rate asks again
    sampled_rows: dict = field(default_factory=dict)


def compile_design(d: Derivation, k_is1, k_is2, with_direct: bool = True) -> CompiledDesign:
    t0 = time.perf_counter()
    ps = d.parsed
    ns = {s.name: v for s, v in ps.constants.items()}
    ns.update({s.name: float(v) for s, v in zip(d.k, k_is1)})
    ns.update({s.name: float(v) for s, v in zip(d.ks, k_is2)})
    src = DesignSource()
    law_args = [*d.x, *d.theta, *d.dc, *d.yd, ps.t]
    law = src.add("gen_law", law_args, [d.alpha[-1], *d.z], ns)
    desired = src.add("gen_desired", [*d.theta, *d.yd, ps.t], d.x_desired, ns)
    xd_sym = [sp.Symbol(f"dot_{s.name}", real=True) for s in d.x]
    flat_F = [f for row in d.residual_F for f in row]
    regressor = src.add("gen_regressor", [*d.x, *xd_sym, ps.u, ps.t], [*flat_F, *d.residual_y], ns)
    carried, step_args = _measured_states(d)
    step_law = src.add("gen_step_law", step_args, [e.xreplace(carried) for e in (d.alpha[-1], *d.z)], ns)
    law_w = weights = step_law_w = None
    if with_direct:
        flat_w = [wij for wi in d.w for wij in wi]
        law_w = src.add("gen_law_w", law_args, [d.alpha[-1], *d.z, *flat_w], ns)
        weights = src.add("gen_weights", [*d.x, *d.theta, *d.yd, ps.t], flat_w, ns)
        step_law_w = src.add("gen_step_law_w", step_args,
                             [e.xreplace(carried) for e in (d.alpha[-1], *d.z, *flat_w)], ns)
    return CompiledDesign(d, law, desired, regressor, law_w, weights, step_law, step_law_w,
                          time.perf_counter() - t0, src)


def _measured_states(d: Derivation):
    """x_j in terms of the controller's measurements, and the step law's arguments."""
    ps = d.parsed
    n = ps.system.n
    sensors = [c.sensor for c in ps.system.channels]
    inputs = [sp.Symbol(f"{'meas' if s == 'reported' else 'e'}_{x.name}", real=True)
              for s, x in zip(sensors, d.x)]
    yd_now = [sp.Symbol(f"yd_now_{k}", real=True) for k in range(n + 1)]
    t_now = sp.Symbol("t_now", real=True)
    at_now = dict(zip(d.yd, yd_now))
    at_now[ps.t] = t_now
    carried = {}
    for j, (sensor, v) in enumerate(zip(sensors, inputs)):
        error = v - d.x_desired[j].xreplace(at_now) if sensor == "reported" else v
        carried[d.x[j]] = d.x_desired[j] + error
    args = [*inputs, *d.theta, *d.dc, *d.yd, ps.t]
    if "reported" in sensors:
        args += [*yd_now, t_now]
    return carried, args
