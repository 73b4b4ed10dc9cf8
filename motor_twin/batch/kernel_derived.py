"""The derived design's session loop, generated into the design's own module and compiled.

A loop compiled with ``njit(cache=True)`` that takes generated functions as arguments misses
numba's disk cache in every process (a function argument is typed by its identity), so the
loop is written out as source beside the design's generated functions (batch/derived.py:
a file named by the digest of its text, where the cache works): the calls to the step law
and the sampled rows are spelled out with the design's arity, everything else is the same
compiled step functions the scalar loop runs:

    plant         plant/step.py's plant_advance on the arrays of plant/layout.py
    tracking      control/law_step.py's tracking_step, control/trajectory_eval.py
    law           the generated gen_step_law (DIARC / IARC, Yao's DIARC paper eq. (20), (27))
                  or gen_step_law_w (DARC), then the drive's limit (plant/saturation.py)
    fast terms    control/general/step.py's fast_terms_step, eq. (21)
    regressor     the generated gen_sampled_rows and row_filter_step, eq. (32)-(34)
    estimator     the generated least-squares step (42)-(43) with the freeze (44) and the
                  reset, or the generated gradient step (41); the projection (5) is
                  control/projection.py's adapt_into; DARC's gain is direct_gain

Each sample follows ``runtime/session.run_session`` with the in-process drive
(``drivers/direct.py``): the plant advances under the command written one sample before,
then the controller reads the encoder and the reported force. The module also holds the
digest of those callees' sources, so a change to any of them gives another file and no
stale compilation is loaded.

Theorem 1's checks run as the loop goes, on the functions the scalar report runs over the
recorded signals (``control/robust.py``): at n >= 3 the run-time check of (29) on V of z1, z2
and z3 (control/theorem1_order_n_step.py, ``_order_n_report``); at n = 2, the rigid motor of
``controller.design: general``, the hand kernel's per-sample check
(batch/compiled_control.rigid_theorem1_sample): the lumped
uncertainty h of each sample, the run-time check of control/theorem1_step.py
(``_rigid_report``) and the a priori check of (29) over control/apriori_rigid.py's bound
(``_apriori_check``). The estimator's online excitation monitor
(control/online_excitation.py) runs in the loop on control/online_excitation_step.py's
functions, its rank-one sums spelled out per row of F over the row's support, and its
cumulative sums at every fold are kept (``grid``) for the sliding verdict over all
parameters. The offline Gram sums of eq. (47) are replayed after the run from the position
and applied force each sample leaves in ``signals`` (batch/pack_derived.py), through the
same function the scalar report calls. A health record's standard errors (health/record.py)
are read, as from a scalar run's recording, off each sample's prediction error and adapting
flag in ``signals`` and the Gamma of the sample the scalar recorder samples last.
"""

from __future__ import annotations

import hashlib
import inspect
from functools import lru_cache

import numpy as np

from motor_twin.control.theorem1_order_n_step import A_MARGIN, A_TOP, A_TRIP, K_EPS, K_LAM, NA as _NA, NK as _NK

# fp[b, F_*]: float parameters of one session
(F_TS, F_RES, F_LIMIT, F_C_TRACK, F_PREVIEW_S, F_C_REG, F_RATE_LIMIT, F_MIN_SPEED, F_ALPHA, F_RHO0, F_RHO1,
 F_RHOMAX, F_LAST_CYCLE, F_TRAJ_END, F_TRAJ_RAMP) = range(15)
# Theorem 1's a priori bound (29) over Omega (control/robust.order_n_theorem1): lambda_v,
# eps_v, V(0) and the weights c_1 m_1, c_2 m_2 of V's z1, z2 part, for readers of fp (the
# loop's check reads its constants at F_AP_K0)
F_AP_LAM, F_AP_EPS, F_AP_V0, F_AP_C1M1, F_AP_C2M2 = range(15, 20)
# the estimator's online excitation monitor (control/online_excitation.py): the decay of its
# Gram matrix per fold and kappa_p (N^2 s)
F_ON_DECAY, F_KAPPA_P = 20, 21
# the run-time check's constants (control/robust.order_n_check_constants), NK of them
F_AP_K0 = 22
# the rigid motor's (n = 2) run-time check of control/robust._rigid_report, from the session's
# own gains and bounds (Assumption 1) as the hand kernel reads them: k1, k2, ks2, the fast
# term's bound (DIARC's d_cM, else 0), the design's delta (N), the friction's velocity scale,
# then the four lower and four upper bounds
F_R_K1 = F_AP_K0 + _NK
F_R_K2, F_R_KS2, F_R_FAST, F_R_DIST, F_R_FVEL = range(F_R_K1 + 1, F_R_K1 + 6)
F_R_LO = F_R_K1 + 6
F_R_HI = F_R_LO + 4
NF = F_R_HI + 4
# ip[b, I_*]: integer parameters
(I_N, I_EST, I_NRAND, I_TRAJ_KIND, I_NBREAK, I_NTERM, I_ON_HOP, I_GAMMA_AT, I_R_COMP, I_R_SHAPE) = range(10)
NI = 10                # I_ON_HOP: samples per fold of the online monitor; I_GAMMA_AT: the sample
                       # whose Gamma the run leaves (the last one a scalar run's recorder samples);
                       # I_R_COMP, I_R_SHAPE: the rigid check's compensation form and friction shape
EST_LEAST_SQUARES, EST_GRADIENT = 0, 1
# pv[b, V_*, :p] (theta_hat(0), bounds, the bounds' widths that scale the monitor's Gram matrix) and nv[b, W_*, :n] (per-channel fast-term settings)
V_THETA0, V_LO, V_HI, V_WIDTH = range(4)
W_GAMMA_D, W_DC_MAX = range(2)
# out[b, O_*]: what the run leaves
(O_EMAX, O_EFINAL, O_Z1SQ, O_USQ, O_DUSQ, O_RESETS, O_FROZEN, O_RATE_LIMITED, O_NO_KKT, O_ADAPT) = range(10)
# max |z2|; the largest right-hand side of (29) over the run and whether every sample's part
# of V stayed under it (1.0) or not (0.0); both only where lambda_v > 0
O_Z2MAX, O_AP_TOP, O_AP_WITHIN = 10, 11, 12
O_THETA = 13           # p final estimates follow, then the online monitor at the end of the run:
                       # its weak-direction count, p ``informed`` (N^2 s), p ``since`` (s, NaN: informed);
# after those (at ``extra_base(p)``): the run-time check's first time outside (s, -1: none),
# its margin, and max |z3|; at n = 2 instead the rigid check's h_max (N), first sample outside
# (-1: none), margin, z1(0) and z2(0), and the a priori check's least eps_v / lambda_v for which
# every sample is inside (29) and max |z1'|; then Gamma after sample ip[I_GAMMA_AT] (p x p,
# row-major; ``gamma_offset``)
X_AP_TRIP, X_AP_MARGIN, X_Z3MAX = range(3)
X_HMAX, X_T1_TRIP, X_T1_MARGIN, X_Z1_0, X_Z2_0, X_AP_REQ, X_AP_DZ1MAX = range(7)
NX = 7
# signals[b, k, SIG_*]: what each sample leaves: the position read and the applied force (the
# excitation of eq. (47) is replayed from them), row 0's prediction error (39) and whether the
# estimator adapted (1.0) or not (0.0) (a health record's standard error is read from them)
SIG_POSITION, SIG_FORCE, SIG_EPS, SIG_ADAPTING = range(4)
NSIG = 4


def _callee_modules():
    from motor_twin.batch import compiled_control
    from motor_twin.control import law_step, online_excitation_step, projection, theorem1_order_n_step, trajectory_eval
    from motor_twin.control.general import step
    from motor_twin.plant import disturbance, electrical_step, layout, rigid_step, saturation, stiction_step
    from motor_twin.plant import step as plant_step
    import sys

    return [compiled_control, law_step, online_excitation_step, projection, theorem1_order_n_step, trajectory_eval, step,
            disturbance, electrical_step, layout, rigid_step, saturation, stiction_step, plant_step, sys.modules[__name__]]


@lru_cache(maxsize=1)
def callee_digest() -> str:
    """The digest of every source file the generated loop calls into (and of this template)."""
    h = hashlib.sha256()
    for module in _callee_modules():
        h.update(inspect.getsource(module).encode())
    return h.hexdigest()[:20]


_HEADER = """
# the session loop of this design (motor_twin/batch/kernel_derived.py); callees' digest {digest}
import math as _mt_math
import numpy as _mt_np
from numba import njit as _mt_njit, prange as _mt_prange
from motor_twin.batch.compiled_control import (adapt_into_compiled as _mt_adapt, tracking_step_compiled as
    _mt_tracking, trajectory_at as _mt_traj)
from motor_twin.control.general.step import (direct_gain as _mt_py_direct_gain, fast_terms_step as
    _mt_py_fast_terms, least_squares_frozen as _mt_py_frozen, least_squares_resetting as _mt_py_resetting,
    row_filter_step as _mt_py_row_filter)
from motor_twin.batch.compiled_control import (negative_pivots_compiled as _mt_on_pivots, online_fold_gram_compiled
    as _mt_on_fold, online_since_compiled as _mt_on_since, schur_diagonal_compiled as _mt_on_schur)
from motor_twin.control.law_step import NTRACK as _MT_NTRACK
from motor_twin.control.projection import NO_KKT_POINT as _MT_NO_KKT, RATE_LIMITED as _MT_RATE_LIMITED
from motor_twin.control.theorem1_order_n_step import (order_n_check as _mt_py_order_n_check, order_n_check_start
    as _mt_py_order_n_start)
from motor_twin.batch.compiled_control import (AP_DZ1MAX as _MT_AP_DZ1MAX, AP_REQ as _MT_AP_REQ,
    NAP as _MT_NAP, linear_difference_gain_compiled as _mt_diff_gain, rigid_theorem1_sample as _mt_t1_sample,
    rigid_theorem1_start as _mt_ap_start, run_time_constants_compiled as _mt_t1_constants,
    run_time_start_compiled as _mt_t1_start)
from motor_twin.control.theorem1_step import (NRUN as _MT_NRUN, R_H_MAX as _MT_R_H_MAX, R_MARGIN as _MT_R_MARGIN,
    R_TRIP as _MT_R_TRIP, R_Z1_0 as _MT_R_Z1_0, R_Z2_0 as _MT_R_Z2_0)
from motor_twin.plant.rigid_step import smooth_sign as _mt_sign
from motor_twin.plant.layout import S_APPLIED as _MT_S_APPLIED, S_X as _MT_S_X, initial_state_compiled as _mt_state0
from motor_twin.plant.rigid_step import encoder_counts_compiled as _mt_counts, limit as _mt_limit, update_truth as _mt_truth
from motor_twin.plant.step import plant_advance as _mt_advance

_mt_direct_gain = _mt_njit(cache=True)(_mt_py_direct_gain)
_mt_fast_terms = _mt_njit(cache=True)(_mt_py_fast_terms)
_mt_frozen = _mt_njit(cache=True)(_mt_py_frozen)
_mt_resetting = _mt_njit(cache=True)(_mt_py_resetting)
_mt_row_filter = _mt_njit(cache=True)(_mt_py_row_filter)
_mt_order_n_check = _mt_njit(cache=True)(_mt_py_order_n_check)
_mt_order_n_start = _mt_njit(cache=True)(_mt_py_order_n_start)
"""

_SESSION = """
@_mt_njit(cache=True)
def mt_derived_session(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs, terms, pv, nv, gam, out,
                       state_out, combos, ncombo, grid, signals):
    n = ip[{I_N}]
    ts = fp[{F_TS}]
    res = fp[{F_RES}]
    ulimit = fp[{F_LIMIT}]
    nrand = ip[{I_NRAND}]
    pstate = _mt_state0(par)
    _mt_truth(pstate, par, steps)
    held = 0.0
    active = 0.0
    target = 0.0
    c_track = fp[{F_C_TRACK}]
    inv_ts = 1.0 / ts
    preview_s = fp[{F_PREVIEW_S}]
    track = _mt_np.zeros(_MT_NTRACK)
    tkind, nb, nterm = ip[{I_TRAJ_KIND}], ip[{I_NBREAK}], ip[{I_NTERM}]
    tend, ramp = fp[{F_TRAJ_END}], fp[{F_TRAJ_RAMP}]
    cur = _mt_np.zeros(1, _mt_np.int64)
    theta = pv[{V_THETA0}, :{P}].copy()
    lo = pv[{V_LO}, :{P}].copy()
    hi = pv[{V_HI}, :{P}].copy()
    gamma_d = nv[{W_GAMMA_D}, :{N}].copy()
    dc_max = nv[{W_DC_MAX}, :{N}].copy()
    dc = _mt_np.zeros({N})
    g = gam[:{P}, :{P}].copy()
    est = ip[{I_EST}]
    rate_limit, min_speed, alpha = fp[{F_RATE_LIMIT}], fp[{F_MIN_SPEED}], fp[{F_ALPHA}]
    rho0, rho1, rho_max = fp[{F_RHO0}], fp[{F_RHO1}], fp[{F_RHOMAX}]
    trace_inv = {P} / rho0
    c_reg = fp[{F_C_REG}]
    hist = _mt_np.zeros(({NSAMPLED_OR_1}, 2))     # s_(k-1), s_(k-2) of each sampled state
    s1 = _mt_np.zeros({NVALUES})
    values = _mt_np.zeros({NVALUES})
    count = 0
    u1 = 0.0
    speed = 0.0
    uh0 = 0.0                # the commands of steps k-1 and k-2
    uh1 = 0.0
    zeta = _mt_np.empty({P})
    tau = _mt_np.empty({P})
    dvec = _mt_np.empty({P})
    work = _mt_np.empty(({P}, {P} + 1))
    fidx = _mt_np.empty({P}, _mt_np.int64)
    hidx = _mt_np.empty({P}, _mt_np.int64)
    fsg = _mt_np.empty({P})
    hsg = _mt_np.empty({P})
    yv = _mt_np.empty({P})
    resets = 0
    frozen_count = 0
    limited_count = 0
    no_kkt = 0
    adapt_count = 0
    last_cycle = fp[{F_LAST_CYCLE}]
    e_max = 0.0
    e_final = 0.0
    any_last = False
    z1sq = 0.0
    usq = 0.0
    dusq = 0.0
    u_prev = 0.0
    z2max = 0.0
{T1_START}
    # the online monitor: no data yet, nothing informed
    on_hop, on_decay, kappa_p = ip[{I_ON_HOP}], fp[{F_ON_DECAY}], fp[{F_KAPPA_P}]
    on_widths = pv[{V_WIDTH}, :{P}].copy()
    on_sums = _mt_np.zeros({NPAIRS})
    on_gram = _mt_np.zeros(({P}, {P}))
    on_work = _mt_np.zeros(({P}, {P}))
    on_inv = _mt_np.zeros(({P}, {P}))
    on_informed = _mt_np.zeros({P})
    on_since = _mt_np.zeros({P})
    on_count = 0
    on_folds = 0
    on_weak = {P}
    gamma_at = ip[{I_GAMMA_AT}]
    for k in range(n):
        t = k * ts
        # drive.read(t): [t_(k-1), t_k) under the held command, then sample
        if k > 0:
            if nrand > 0:
                held = randoms[k - 1]
            _mt_advance(pstate, par, ripple, steps, sines, active, ts, held)
        active = target
        pos = _mt_counts(pstate[_MT_S_X], res) * res
        f_meas = pstate[_MT_S_APPLIED]
        signals[k, {SIG_POSITION}] = pos
        signals[k, {SIG_FORCE}] = f_meas
        # ctrl.step(t, pos, f_meas): tracking signals, then the law at the preview instant
        now = _mt_traj(tkind, t, breaks, coeffs, nb, tend, terms, nterm, ramp, cur)
        z1, dz1 = _mt_tracking(track, pos, now[0], c_track, inv_ts)
        ff = _mt_traj(tkind, t + preview_s, breaks, coeffs, nb, tend, terms, nterm, ramp, cur)
{HEAD}
        lout = {LAW}({LAW_ARGS})
        u = _mt_limit(lout[0], ulimit)
{CONTROL}
        uh1 = uh0
        uh0 = u
        target = u                     # drive.write(u)
        if k == gamma_at:
            for i in range({P}):
                for j in range({P}):
                    out[{O_GAMMA} + {P} * i + j] = g[i, j]
        ez = lout[1]
        az1 = abs(ez)
        if az1 > e_max:
            e_max = az1
        if t >= last_cycle:
            any_last = True
            if az1 > e_final:
                e_final = az1
        z1sq += ez * ez
        usq += u * u
        if k > 0:
            du = u - u_prev
            dusq += du * du
        u_prev = u
        ez2 = lout[2]
        az2 = abs(ez2)
        if az2 > z2max:
            z2max = az2
{T1_STEP}
    out[{O_Z2MAX}] = z2max
{T1_OUT}
    out[{O_EMAX}] = e_max
    out[{O_EFINAL}] = e_final if any_last else e_max
    out[{O_Z1SQ}] = z1sq
    out[{O_USQ}] = usq
    out[{O_DUSQ}] = dusq
    out[{O_RESETS}] = resets
    out[{O_FROZEN}] = frozen_count
    out[{O_RATE_LIMITED}] = limited_count
    out[{O_NO_KKT}] = no_kkt
    out[{O_ADAPT}] = adapt_count
    for i in range({P}):
        out[{O_THETA} + i] = theta[i]
    out[{O_THETA} + {P}] = on_weak
    for i in range({P}):
        out[{O_THETA} + {P} + 1 + i] = on_informed[i]
        out[{O_THETA} + 2 * {P} + 1 + i] = on_since[i]
    for i in range(pstate.shape[0]):
        state_out[i] = pstate[i]


@_mt_njit(cache=True, parallel=True)
def mt_derived_batch(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs, terms, pv, nv, gam, out,
                     state_out, combos, ncombo, grid, signals):
    for b in _mt_prange(fp.shape[0]):
        mt_derived_session(fp[b], ip[b], par[b], ripple[b], steps[b], sines[b], randoms[b], breaks[b], coeffs[b],
                           terms[b], pv[b], nv[b], gam[b], out[b], state_out[b], combos, ncombo, grid[b],
                           signals[b])
"""

# the projection's flags into the counters, after any adapt_into call
_COUNT = """{pad}if fl & _MT_RATE_LIMITED:
{pad}    limited_count += 1
{pad}if fl & _MT_NO_KKT:
{pad}    no_kkt += 1"""

_INDIRECT = """        _mt_fast_terms(dc, lout, gamma_d, dc_max, ts, {N})
        # the estimator's rows at t_(k-1) (the input applied over [t_(k-1), t_k): {APPLIED})
        applied = {APPLIED}
        count += 1
        if count >= 3:
            raw = gen_sampled_rows({ROW_ARGS})
            speed = _mt_row_filter(raw, s1, values, count == 3, c_reg)
{SHIFT}
        u1 = applied
        gate = count >= 3 and speed >= min_speed
        if gate:
            signals[k, {SIG_ADAPTING}] = 1.0
        # the online monitor (EstimatorBase._monitor): the used sample's sum over rows of
        # F_r F_r', then every on_hop samples a fold
        if gate:
{ONLINE_ADD}
        on_count += 1
        if on_count >= on_hop:
            on_count = 0
            on_folds += 1
            for m in range({NPAIRS}):
                grid[on_folds, m] = grid[on_folds - 1, m] + on_sums[m]
            _mt_on_fold(on_gram, on_sums, on_widths, ts, on_decay)
            on_weak = _mt_on_pivots(on_gram, kappa_p, on_work)
            _mt_on_schur(on_gram, on_work, on_inv, on_informed)
            _mt_on_since(on_informed, on_since, kappa_p, on_folds * on_hop * ts)
        if est == {EST_LEAST_SQUARES}:
            eps_r, fro2, norm, zg, q = gen_rls_gain(g, values, theta, ts)
            signals[k, {SIG_EPS}] = eps_r[0]
            if gate:
                adapt_count += 1
                for i in range({P}):
                    zeta[i] = zg[i]
                fl = _mt_adapt(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec, work, fidx, fsg,
                               hidx, hsg, yv)
{COUNT3}
                grow = 1.0 + alpha * ts
                if _mt_frozen(gen_rls_trace(g), grow, rho_max, (fl & _MT_RATE_LIMITED) != 0):
                    frozen_count += 1
                else:
                    gen_rls_covariance(g, q, ts / norm, grow)
                    trace_inv, was_reset = _mt_resetting(g, trace_inv, fro2, ts, grow, rho0, rho1)
                    if was_reset:
                        resets += 1
        else:
            eps_g, fro2_g, zgg = gen_gradient_gain(g, values, theta, 1.0)
            signals[k, {SIG_EPS}] = eps_g[0]
            if gate:
                adapt_count += 1
                for i in range({P}):
                    zeta[i] = zgg[i]
                fl = _mt_adapt(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec, work, fidx, fsg,
                               hidx, hsg, yv)
{COUNT3}"""

_DIRECT = """        _mt_direct_gain(lout, {N}, {P}, g, tau, zeta)
        adapt_count += 1
        fl = _mt_adapt(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec, work, fidx, fsg, hidx, hsg,
                       yv)
{COUNT2}"""

# Theorem 1 at n >= 3: the run-time check of V with z1, z2, z3 against the a priori bound, as
# control/robust._order_n_report runs it on the recorded z1, z2, z3
_ORDER_N_START = """    z3max = 0.0
    ap_k = fp[{F_AP_K0}:{F_AP_K0} + {NK}].copy()
    ap_acc = _mt_np.zeros({NA})
    _mt_order_n_start(ap_acc, ap_k)
    ap_on = ap_k[{K_LAM}] > 0.0 and ap_k[{K_EPS}] < _mt_np.inf"""
_ORDER_N_STEP = """        ez3 = lout[3]
        if abs(ez3) > z3max:
            z3max = abs(ez3)
        if ap_on:
            _mt_order_n_check(ap_acc, ap_k, t, ez, ez2, ez3, t)"""
_ORDER_N_OUT = """    out[{O_AP_TOP}] = ap_acc[{A_TOP}]
    out[{O_AP_WITHIN}] = 1.0 if ap_acc[{A_TRIP}] < 0.0 else 0.0
    out[{XB} + {X_AP_TRIP}] = ap_acc[{A_TRIP}]
    out[{XB} + {X_AP_MARGIN}] = ap_acc[{A_MARGIN}]
    out[{XB} + {X_Z3MAX}] = z3max"""

# Theorem 1 at n = 2 (the rigid motor), the block of the hand kernel (batch/kernel.py) on the
# same compiled step functions called the same way: h(t) of control/robust.lumped_uncertainty_N
# from the sample's z1, z2 and the compensation form, the run-time check of
# control/theorem1_step.py with h_max so far, and the a priori check of (29) with V(0) and the
# state region of control/apriori_rigid.py
_RIGID_START = """    r_k1, r_k2, r_ks2 = fp[{F_R_K1}], fp[{F_R_K2}], fp[{F_R_KS2}]
    r_fast, r_dist = fp[{F_R_FAST}], fp[{F_R_DIST}]
    r_inv_vs = 1.0 / fp[{F_R_FVEL}]
    r_comp, r_shape = ip[{I_R_COMP}], ip[{I_R_SHAPE}]
    r_lo = fp[{F_R_LO}:{F_R_LO} + 4].copy()
    r_hi = fp[{F_R_HI}:{F_R_HI} + 4].copy()
    r_diff_gain = _mt_diff_gain(r_comp, r_k1, r_lo, r_hi)
    t1 = _mt_np.empty(_MT_NRUN)
    _mt_t1_start(t1)
    t1_lam, t1_ratio, t1_four = _mt_t1_constants(r_k2, r_ks2, r_lo, r_hi)
    r_tol = 1.0 + 1e-9
    ap_lam, ap_c1m1, ap_c2m2, ap_v0 = fp[{F_AP_LAM}], fp[{F_AP_C1M1}], fp[{F_AP_C2M2}], fp[{F_AP_V0}]
    ap = _mt_np.empty(_MT_NAP)
    _mt_ap_start(ap, r_k1, r_inv_vs, r_diff_gain, r_fast, r_dist, r_ks2, t1_lam, t1_ratio, t1_four, ap_lam,
                 ap_c1m1, ap_c2m2, ap_v0, r_tol)"""
_RIGID_STEP = """        vd, ad = ff[1], ff[2]
        sf_vd = _mt_sign(r_shape, vd, r_inv_vs)
        _mt_t1_sample(t1, ap, k, t, ez, ez2, vd, ad, sf_vd, r_comp, r_shape, r_lo, r_hi)"""
_RIGID_OUT = """    out[{XB} + {X_HMAX}] = t1[_MT_R_H_MAX]
    out[{XB} + {X_T1_TRIP}] = t1[_MT_R_TRIP]
    out[{XB} + {X_T1_MARGIN}] = t1[_MT_R_MARGIN]
    out[{XB} + {X_Z1_0}] = t1[_MT_R_Z1_0]
    out[{XB} + {X_Z2_0}] = t1[_MT_R_Z2_0]
    out[{XB} + {X_AP_REQ}] = ap[_MT_AP_REQ]
    out[{XB} + {X_AP_DZ1MAX}] = ap[_MT_AP_DZ1MAX]"""

_INDICES = {k: v for k, v in globals().items() if k[:2] in ("F_", "I_", "V_", "W_", "O_", "X_", "A_", "K_")
            or k.startswith(("EST_", "SIG_"))}


def loop_source(design, rows, n: int, p: int, direct: bool, functions) -> str:
    """The loop's source for one design: ``design`` the generated law's layout (a
    derive.CompiledDesign), ``rows`` its sampled rows (sampled.SampledRows), ``functions``
    the names of the generated functions before it in the module (compiled here too)."""
    if n < 2:
        raise ValueError(f"the derived loop needs n >= 2 (z1 and z2 for Theorem 1's check), not n = {n}")
    sys_ = design.derivation.parsed.system
    sensors = [c.sensor for c in sys_.channels]
    gains = [c.reported_gain for c in sys_.channels]
    head = []
    for j, sensor in enumerate(sensors):
        if sensor == "position":
            head += [f"        h{j} = z1", f"        smp{j} = pos"]
        elif sensor == "difference":
            head.append(f"        h{j} = dz1")
        else:
            head += [f"        h{j} = f_meas / {float(gains[j])!r}", f"        smp{j} = h{j}"]
    reported = "reported" in sensors
    args = [f"h{j}" for j in range(n)] + [f"theta[{i}]" for i in range(p)] + [f"dc[{i}]" for i in range(n)]
    args += [f"ff[{i}]" for i in range(n + 1)] + ["t + preview_s"]
    if reported:
        args += [f"now[{i}]" for i in range(n + 1)] + ["t"]
    fields = dict(_INDICES, N=n, P=p, O_GAMMA=gamma_offset(p), NPAIRS=p * (p + 1) // 2, HEAD="\n".join(head),
                  LAW="gen_step_law_w" if direct else "gen_step_law", LAW_ARGS=", ".join(args),
                  NSAMPLED_OR_1=max(1, len(rows.sampled)), NVALUES=len(rows.entries) + 1,
                  NK=_NK, NA=_NA, XB=extra_base(p))
    blocks = (_RIGID_START, _RIGID_STEP, _RIGID_OUT) if n == 2 else (_ORDER_N_START, _ORDER_N_STEP, _ORDER_N_OUT)
    fields.update(zip(("T1_START", "T1_STEP", "T1_OUT"), (b.format(**fields) for b in blocks)))
    if direct:
        control = _DIRECT.format(N=n, P=p, COUNT2=_COUNT.format(pad="        "))
    else:
        row_args = []
        for m, j in enumerate(rows.sampled):
            row_args += [f"smp{j}", f"hist[{m}, 0]", f"hist[{m}, 1]"]
        row_args += [f"theta[{i}]" for i in range(p)] + ["u1", "applied", "t - ts"]
        shift = []
        for m, j in enumerate(rows.sampled):
            shift += [f"        hist[{m}, 1] = hist[{m}, 0]", f"        hist[{m}, 0] = smp{j}"]
        control = _INDIRECT.format(N=n, P=p, NPAIRS=p * (p + 1) // 2, ONLINE_ADD=_online_add(design, rows, p),
                                   SIG_EPS=SIG_EPS, SIG_ADAPTING=SIG_ADAPTING,
                                   APPLIED="uh1" if reported else "f_meas",
                                   ROW_ARGS=", ".join(row_args), SHIFT="\n".join(shift) or "        pass",
                                   EST_LEAST_SQUARES=EST_LEAST_SQUARES, COUNT3=_COUNT.format(pad="                "))
    fields["CONTROL"] = control
    wraps = "".join(f"{name} = _mt_njit(cache=True)({name})\n" for name in functions)
    return _HEADER.format(digest=callee_digest()) + wraps + _SESSION.format(**fields)


def _online_add(design, rows, p: int) -> str:
    """OnlineExcitation.add_rows spelled out: per row r of the filtered F (``values`` at the
    entries of ``rows``, 0.0 elsewhere) and each pair i <= j inside the row's support, in the
    same order, on_sums[pair] += F_r,i F_r,j."""
    where = {(r, col): m for m, (r, col) in enumerate(rows.entries) if col is not None}
    pairs = [(i, j) for i in range(p) for j in range(i, p)]
    lines = []
    for r, row in enumerate(design.derivation.residual_F):
        sup = [j for j, f in enumerate(row) if f != 0]
        for m, (i, j) in enumerate(pairs):
            if i in sup and j in sup:
                a, b = (f"values[{where[(r, c)]}]" if (r, c) in where else "0.0" for c in (i, j))
                lines.append(f"            on_sums[{m}] += {a} * {b}")
    return "\n".join(lines) or "            pass"


def module_text(sources, loop: str) -> str:
    """One module: the generated sources (codegen.DesignSource) one after the other, then the
    loop. A constant two sources define must be the same number in both."""
    seen: dict = {}
    for src in sources:
        for key, value in src.constants.items():
            if key in seen and seen[key] != value:
                raise ValueError(f"constant {key}: two values in one design module ({seen[key]!r}, {value!r})")
            seen[key] = value
    return "\n\n".join(src.text() for src in sources) + "\n" + loop


def extra_base(p: int) -> int:
    """Where the outputs after the online monitor's start (X_*)."""
    return O_THETA + 3 * p + 1


def gamma_offset(p: int) -> int:
    """Where Gamma (p x p) starts in a session's outputs: after the estimates, the monitor and X_*."""
    return extra_base(p) + NX


def empty_outputs(batch: int, p: int) -> np.ndarray:
    return np.zeros((batch, gamma_offset(p) + p * p))


def empty_grid(batch: int, p: int, folds: int) -> np.ndarray:
    """The monitor's cumulative sums (p (p + 1) / 2 pairs) at the start and at each fold."""
    return np.zeros((batch, folds + 1, p * (p + 1) // 2))
