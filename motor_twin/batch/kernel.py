"""The batch kernel: many in-process sessions in one compiled call (numba).

Each session is the scalar reference loop of ``runtime/session.py`` with the in-process
drive (``drivers/direct.py``), over plain float arrays so that numba compiles it. The plant
is not written here: each sample calls ``plant/step.py``'s ``plant_advance`` on the arrays of
``plant/layout.py``, the compiled step the scalar plant calls, with the random disturbance
read from the session's precomputed stream (``plant/disturbance.RandomStream``). The
regressor filters and estimators (eq. (34)-(44)) are the step functions of
``control/estimator_step.py``, the projection (3)-(5) is ``control/projection.adapt_into``,
the tracking signals and the laws (DIARC / IARC eq. (20), (21), (27), DARC, PID) are
``control/law_step.py`` and the compensation rows ``control/compensation.py``, all compiled
(``batch/compiled_control.py``): the very code the scalar controllers run, so IEEE
arithmetic without fast-math gives the same floats and the batch reproduces the scalar run
(tested: ``tests/test_batch.py``).

Nothing is stored per cycle. The metrics of ``telemetry/metrics.py``, Theorem 1's run-time
check (n = 2: ``control/theorem1_step.py``, the step the report runs), the a priori check of
``control/robust.py`` and the Gram sums of the filtered regressor
for the excitation measure (eq. 47, ``control/excitation.py``) are accumulated as the loop
runs. Sessions are independent: ``prange`` spreads them over the cores numba is given.

Array layout (one row per session) is defined in ``motor_twin/batch/pack.py``.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit, prange

from motor_twin.batch.compiled_control import (
    AP_DZ1MAX, AP_REQ, NAP, adapt_into_compiled, arc_step_compiled, darc_gain_compiled,
    filter_gain_compiled, gradient_gain_compiled, inertia_row_and_velocity_compiled,
    least_squares_covariance_compiled, least_squares_gain_compiled, linear_difference_gain_compiled,
    negative_pivots_compiled, online_add4_compiled, online_fold_gram_compiled,
    online_since_compiled, pid_step_compiled, prediction_error_compiled, regressor_differences_compiled,
    regressor_filter_compiled, regressor_reset_compiled, rigid_theorem1_sample, rigid_theorem1_start,
    run_time_constants_compiled, run_time_start_compiled, schur_diagonal_compiled, tracking_step_compiled,
    trajectory_at)
from motor_twin.control.compensation import STATE
from motor_twin.control.estimator_step import (
    C_FORCE, C_VELOCITY, FROZEN, NCHANNEL, NHIST, RESET)
from motor_twin.control.law_step import L_DC_HAT, NLAW, NTRACK
from motor_twin.control.projection import NO_KKT_POINT, RATE_LIMITED
from motor_twin.control.theorem1_step import NRUN, R_H_MAX, R_MARGIN, R_TRIP, R_Z1_0, R_Z2_0
from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.layout import (
    P_COUL, P_VISC, S_APPLIED, S_MASS, S_TRUTH_OFFSET, S_X, initial_state_compiled)
from motor_twin.plant.rigid_step import encoder_counts_compiled, limit, smooth_sign, update_truth
from motor_twin.plant.step import plant_advance
from motor_twin.telemetry.recorder import COV_EVERY

# ---- float parameters, fp[b, F_*] ---------------------------------------------------------
(F_TS, F_FLIMIT, F_FVEL, F_RES, F_K1, F_K2, F_KS2, F_GAMMA_D, F_DC_MAX, F_PID_HZ, F_VEL_HZ,
 F_PREVIEW, F_FILTER_HZ, F_ALPHA, F_RHO0, F_RHO1, F_RHOMAX, F_RATE_LIMIT, F_MIN_SPEED,
 F_LAST_CYCLE, F_TRAJ_END, F_TRAJ_RAMP, F_DIST_BOUND) = range(23)
F_LO = 23          # 4 lower bounds
F_HI = 27          # 4 upper bounds
F_THETA0 = 31      # 4 initial estimates
F_GAMMA = 35       # 16 entries: estimator gradient Gamma (row-major)
F_DGAMMA = 51      # 16 entries: DARC Gamma
F_AP_LAM, F_AP_C1M1, F_AP_C2M2 = 67, 68, 69   # Theorem 1 a priori: lambda_v and the weights of V
F_AP_V0 = 70       # V(0) the a priori bound assumes
F_ON_DECAY, F_KAPPA_P = 71, 72   # online excitation monitor: decay per hop, kappa_p (N^2 s)
NF = 73
# the plant's own parameters are its row of ``par`` (motor_twin/plant/layout.py)

# ---- integer parameters, ip[b, I_*] -------------------------------------------------------
(I_N, I_KIND, I_EST, I_SHAPE, I_COMP, I_NRAND, I_TRAJ_KIND, I_NBREAK, I_NTERM, I_NCHECK,
 I_PE_HOP, I_ON_HOP) = range(12)
NI = 12            # I_PE_HOP: samples per hop of the sliding excitation grid (persistent_excitation.py);
                   # I_ON_HOP: samples per fold of the online monitor (online_excitation.py)

KIND_DIARC, KIND_IARC, KIND_DARC, KIND_PID = 0, 1, 2, 3

# ---- outputs, out[b, O_*] -----------------------------------------------------------------
(O_EMAX, O_EFINAL, O_Z1SQ, O_USQ, O_DUSQ, O_HMAX, O_T1_TRIP, O_T1_MARGIN, O_Z1_0, O_Z2_0,
 O_Z2MAX, O_DC_FINAL, O_RESETS, O_FROZEN, O_ADAPT, O_RATE_LIMITED) = range(16)
# O_T1_TRIP: first sample outside the run-time bound (-1: none); O_T1_MARGIN: its margin
O_THETA = 16       # 4 final estimates
O_TRUTH = 20       # 4 final true parameters
O_AP_REQ = 24      # least eps_v / lambda_v for which every sample is inside (29)
O_AP_V0 = 25       # V(0)
O_AP_DZ1MAX = 26   # max |z1'| = |z2 - k1 z1|, against the a priori bound's state region
O_GAMMA = 27       # 16 entries: Gamma at the last sample a recorder keeps it (row-major)
# prediction error (39) over the second half of the run where the estimator adapted: count,
# sum, sum of squares, and the blocks of EPS_BLOCK samples (count, sum of squared block sums)
# for the batch-means variance of motor_twin/health/confidence.py
O_EPS_N, O_EPS_SUM, O_EPS_SQ, O_EPS_BLOCKS, O_EPS_BLOCKSQ = 43, 44, 45, 46, 47
O_NO_KKT = 48      # samples where the projection found no KKT point (the estimate then held)
# the online excitation monitor at the end of the run (control/online_excitation.py): the weak
# direction count, informed[j] (N^2 s) and since when each was uninformed (s; NaN: informed)
O_ON_WEAK = 49
O_INFORMED = 50    # 4 entries
O_UNINFORMED_SINCE = 54   # 4 entries
NO = 58
EPS_BLOCK = 256    # the same as motor_twin/health/confidence.EPS_BLOCK (a test holds them equal)


# ---- the online excitation monitor ------------------------------------------------------------

@leaf
def _online_excitation_fold(on, gram, sums, widths, work, inv, informed, since, ts, decay, kappa_p, hop):
    """The fold of the estimator's online monitor that ends a hop, as ``OnlineExcitation.fold``
    does it (the same step functions, compiled); the kernel adds each sample's products and
    counts the hop's samples itself (``on``: [samples of the current hop, folds, weak count]),
    so that this call, with its eight arrays, is made once a hop and not once a sample."""
    on[0] = 0
    on[1] += 1
    online_fold_gram_compiled(gram, sums, widths, ts, decay)
    on[2] = negative_pivots_compiled(gram, kappa_p, work)
    schur_diagonal_compiled(gram, work, inv, informed)
    online_since_compiled(informed, since, kappa_p, on[1] * hop * ts)


@njit(cache=True)
def _online_excitation_new(lo, hi):
    """The monitor's state before the first sample, as OnlineExcitation starts: (counters
    [samples of the hop, folds, weak = 4: nothing informed], G, sums, widths, scratch x 2,
    informed, since = 0: uninformed from the start)."""
    on = np.zeros(3, np.int64)
    on[2] = 4
    widths = np.empty(4)
    for i in range(4):
        widths[i] = hi[i] - lo[i]
    return (on, np.zeros((4, 4)), np.zeros(10), widths, np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(4),
            np.zeros(4))


@leaf
def _online_excitation_out(out, on, informed, since):
    out[O_ON_WEAK] = on[2]
    for i in range(4):
        out[O_INFORMED + i] = informed[i]
        out[O_UNINFORMED_SINCE + i] = since[i]


# ---- one session ----------------------------------------------------------------------------

@njit(cache=True)
def _run_one(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs, terms,
             checks, gram, pe_grid, out, combos, ncombo):
    n = ip[I_N]
    kind = ip[I_KIND]
    ts = fp[F_TS]
    shape = ip[I_SHAPE]
    inv_vs = 1.0 / fp[F_FVEL]
    # ---------------- plant (plant/step.py over the arrays of plant/layout.py)
    flimit = fp[F_FLIMIT]
    res = fp[F_RES]
    nrand = ip[I_NRAND]
    pstate = initial_state_compiled(par)
    update_truth(pstate, par, steps)
    held_random = 0.0
    # ---------------- drive (DirectDrive)
    active = 0.0
    target = 0.0
    # ---------------- tracking signals
    c_track = 1.0 - math.exp(-2.0 * math.pi * fp[F_VEL_HZ] * ts)
    inv_ts = 1.0 / ts
    preview_s = fp[F_PREVIEW] * ts
    track = np.zeros(NTRACK)
    tkind = ip[I_TRAJ_KIND]
    nb = ip[I_NBREAK]
    nterm = ip[I_NTERM]
    tend, ramp = fp[F_TRAJ_END], fp[F_TRAJ_RAMP]
    cur = np.zeros(1, np.int64)
    # ---------------- controller
    k1, k2, ks2 = fp[F_K1], fp[F_K2], fp[F_KS2]
    kfb = k2 + ks2
    gamma_d = fp[F_GAMMA_D] if kind == KIND_DIARC else 0.0
    dc_max = fp[F_DC_MAX]
    comp = ip[I_COMP]
    pid_kd = k2 + ks2
    pid_ki = pid_kd * k1 * 2.0 * math.pi * fp[F_PID_HZ]
    law = np.zeros(NLAW)
    theta = np.empty(4)
    lo = np.empty(4)
    hi = np.empty(4)
    for i in range(4):
        theta[i] = fp[F_THETA0 + i]
        lo[i] = fp[F_LO + i]
        hi[i] = fp[F_HI + i]
    diff_gain = linear_difference_gain_compiled(comp, k1, lo, hi)
    g = np.zeros((4, 4))
    est = ip[I_EST]
    if kind == KIND_DARC:
        for i in range(4):
            for j in range(4):
                g[i, j] = fp[F_DGAMMA + 4 * i + j]
    elif est == 1:
        for i in range(4):
            for j in range(4):
                g[i, j] = fp[F_GAMMA + 4 * i + j]
    else:
        for i in range(4):
            g[i, i] = fp[F_RHO0]
    rho0, rho1, rho_max = fp[F_RHO0], fp[F_RHO1], fp[F_RHOMAX]
    alpha = fp[F_ALPHA]
    rate_limit = fp[F_RATE_LIMIT]
    min_speed = fp[F_MIN_SPEED]
    trace_inv = 4.0 / rho0
    resets = 0
    frozen_count = 0
    adapt_count = 0
    limited_count = 0
    zeta = np.empty(4)
    qv = np.empty(4)                      # Gamma phi_f of least squares
    # scratch of control.projection.adapt_into
    dvec = np.empty(4)
    work = np.empty((4, 5))
    fidx = np.empty(4, np.int64)
    hidx = np.empty(4, np.int64)
    fsg = np.empty(4)
    hsg = np.empty(4)
    yv = np.empty(4)
    no_kkt = 0
    # ---------------- regressor filters (MotorRegressor), run for every design (eq. 47)
    c_reg = filter_gain_compiled(ts, fp[F_FILTER_HZ])
    hist = np.empty(NHIST)
    raw = np.empty(NCHANNEL)
    s1 = np.empty(NCHANNEL)
    s2 = np.empty(NCHANNEL)
    regressor_reset_compiled(hist, raw, s1, s2)
    phi = s2[0:4]                         # a view: phi_f as the filters leave it
    reg_ready = False
    # ---------------- accumulators
    ncheck = ip[I_NCHECK]
    ci = 0
    acc = np.zeros(10)
    pe_hop = ip[I_PE_HOP]
    pe_acc = np.zeros(10)          # the same sums over the samples the estimator's gate let through
    pe_left = 0                    # samples before the next point of the sliding grid
    pe_point = 0
    # the estimator's online monitor (DIARC, IARC): control/online_excitation.py's state
    on_state, on_gram, on_sums, on_widths, on_work, on_inv, on_informed, on_since = _online_excitation_new(lo, hi)
    on_decay, on_kappa, on_hop = fp[F_ON_DECAY], fp[F_KAPPA_P], ip[I_ON_HOP]
    last_cycle = fp[F_LAST_CYCLE]
    e_max = 0.0
    e_final = 0.0
    z1sq = 0.0
    usq = 0.0
    dusq = 0.0
    u_prev = 0.0
    z2max = 0.0
    sf_vd = 0.0
    # Theorem 1's run-time check (control/theorem1_step.py), as control.robust._rigid_report runs it
    t1 = np.empty(NRUN)
    run_time_start_compiled(t1)
    t1_lam, t1_ratio, t1_four = run_time_constants_compiled(k2, ks2, lo, hi)
    t1_fast = dc_max if kind == KIND_DIARC else 0.0
    tol = 1.0 + 1e-9
    ap_lam, ap_c1m1, ap_c2m2 = fp[F_AP_LAM], fp[F_AP_C1M1], fp[F_AP_C2M2]
    ap_v0 = fp[F_AP_V0]
    ap = np.empty(NAP)
    rigid_theorem1_start(ap, k1, inv_vs, diff_gain, t1_fast, fp[F_DIST_BOUND], ks2, t1_lam, t1_ratio, t1_four,
                         ap_lam, ap_c1m1, ap_c2m2, ap_v0, tol)
    half = n // 2
    eps_n = 0.0
    eps_s = 0.0
    eps_q = 0.0
    blk = 0.0
    blk_n = 0
    nblk = 0.0
    blk_sq = 0.0
    gamma_at = COV_EVERY * ((n - 1) // COV_EVERY)
    for k in range(n):
        t = k * ts
        # ====== drive.read(t): the held command over [t_{k-1}, t_k), then sample
        if k > 0:
            if nrand > 0:                                 # disturbance.advance()
                held_random = randoms[k - 1]
            plant_advance(pstate, par, ripple, steps, sines, active, ts, held_random)
        active = target
        pos = encoder_counts_compiled(pstate[S_X], res) * res
        f_meas = pstate[S_APPLIED]
        # ====== ctrl.step(t, pos, f_meas): tracking signals
        xd = trajectory_at(tkind, t, breaks, coeffs, nb, tend, terms, nterm, ramp, cur)[0]
        z1, dz1 = tracking_step_compiled(track, pos, xd, c_track, inv_ts)
        ff = trajectory_at(tkind, t + preview_s, breaks, coeffs, nb, tend, terms, nterm, ramp, cur)
        z2 = dz1 + k1 * z1
        vd, ad = ff[1], ff[2]
        if kind == KIND_PID:
            u = pid_step_compiled(law, pid_kd, pid_ki, z2, z1, ts, flimit)
        else:
            p0, p1 = inertia_row_and_velocity_compiled(comp, k1, ad, vd, dz1)
            # the desired forms take Sf at x1d' itself: one Sf(x1d') serves the law and the
            # run-time check below (the same argument, so the same float)
            sf_vd = smooth_sign(shape, vd, inv_vs)
            p2 = smooth_sign(shape, p1, inv_vs) if comp == STATE else sf_vd
            if kind == KIND_DARC:
                u = limit(arc_step_compiled(law, p0, p1, p2, theta, kfb, z2, ts, 0.0, 0.0), flimit)
                darc_gain_compiled(g, p0, p1, p2, -1.0, z2, zeta)
                fl = adapt_into_compiled(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec, work,
                                         fidx, fsg, hidx, hsg, yv)
                if fl & RATE_LIMITED:
                    limited_count += 1
                if fl & NO_KKT_POINT:
                    no_kkt += 1
                adapt_count += 1
            else:
                u = limit(arc_step_compiled(law, p0, p1, p2, theta, kfb, z2, ts, gamma_d, dc_max), flimit)  # (20), (21)
        # ====== regressor filters (34), aligned on t_{k-1}
        ready, rv = regressor_differences_compiled(hist, raw, pos, ts)
        if ready:
            reg_ready = True
            regressor_filter_compiled(hist, raw, s1, s2, True, smooth_sign(shape, rv, inv_vs), pos, f_meas,
                                      c_reg)
        else:
            regressor_filter_compiled(hist, raw, s1, s2, False, 0.0, pos, f_meas, c_reg)
        rspeed = abs(s2[C_VELOCITY])
        # ====== indirect estimator, section 3.3 (DIARC, IARC)
        if kind == KIND_DIARC or kind == KIND_IARC:
            eps = prediction_error_compiled(phi, theta, s2[C_FORCE])                   # (39)
            if reg_ready and rspeed >= min_speed:
                adapt_count += 1
                if k >= half:
                    eps_n += 1.0
                    eps_s += eps
                    eps_q += eps * eps
                    blk += eps
                    blk_n += 1
                    if blk_n == EPS_BLOCK:
                        blk_sq += blk * blk
                        nblk += 1.0
                        blk = 0.0
                        blk_n = 0
                if est == 0:
                    norm = least_squares_gain_compiled(g, phi, eps, ts, qv, zeta)                 # (43)
                    fl = adapt_into_compiled(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec,
                                             work, fidx, fsg, hidx, hsg, yv)                    # (5)
                    fl, trace_inv = least_squares_covariance_compiled(
                        g, phi, qv, norm, ts, alpha, rho0, rho1, rho_max, fl, trace_inv)          # (42), (44)
                    if fl & FROZEN:
                        frozen_count += 1
                    if fl & RESET:
                        resets += 1
                else:
                    gradient_gain_compiled(g, phi, eps, 1.0, zeta)                               # (41)
                    fl = adapt_into_compiled(theta, zeta, g, lo, hi, rate_limit, ts, combos, ncombo, dvec,
                                             work, fidx, fsg, hidx, hsg, yv)                    # (5)
                if fl & RATE_LIMITED:
                    limited_count += 1
                if fl & NO_KKT_POINT:
                    no_kkt += 1
            # one sample of EstimatorBase._monitor / OnlineExcitation.tick: the sample's products
            # when the gate let it through, and every on_hop samples a fold
            if reg_ready and rspeed >= min_speed:
                online_add4_compiled(on_sums, phi[0], phi[1], phi[2], phi[3])
            on_state[0] += 1
            if on_state[0] >= on_hop:
                _online_excitation_fold(on_state, on_gram, on_sums, on_widths, on_work, on_inv, on_informed,
                                        on_since, ts, on_decay, on_kappa, on_hop)
        # ====== drive.write(u)
        target = u
        if k == gamma_at:     # the last Gamma a scalar run's recorder keeps (one every COV_EVERY)
            for i in range(4):
                for j in range(4):
                    out[O_GAMMA + 4 * i + j] = g[i, j]
        # ====== what the recorder and the report would have computed
        az1 = abs(z1)
        if az1 > e_max:
            e_max = az1
        if t >= last_cycle and az1 > e_final:
            e_final = az1
        z1sq += z1 * z1
        usq += u * u
        if k > 0:
            du = u - u_prev
            dusq += du * du
        u_prev = u
        az2 = abs(z2)
        if az2 > z2max:
            z2max = az2
        if kind != KIND_PID:
            # h(t), the run-time check and the a priori check of (29) for this sample
            rigid_theorem1_sample(t1, ap, k, t, z1, z2, vd, ad, sf_vd, comp, shape, lo, hi)
        # Gram sums of the filtered regressor (eq. 47), cumulative at the checkpoints
        while ci < ncheck and checks[ci] == k:
            for i in range(10):
                gram[ci, i] = acc[i]
            ci += 1
        if pe_left == 0:               # k is a multiple of pe_hop (a countdown: no integer division per sample)
            for i in range(10):
                pe_grid[pe_point, i] = pe_acc[i]
            pe_point += 1
            pe_left = pe_hop
        pe_left -= 1
        gate_open = reg_ready and rspeed >= min_speed
        m_ = 0
        for i in range(4):
            for j in range(i, 4):
                pp = phi[i] * phi[j]
                acc[m_] += pp
                if gate_open:
                    pe_acc[m_] += pp
                m_ += 1
    while ci < ncheck:
        for i in range(10):
            gram[ci, i] = acc[i]
        ci += 1
    if n % pe_hop == 0:
        for i in range(10):
            pe_grid[n // pe_hop, i] = pe_acc[i]
    out[O_EMAX] = e_max
    out[O_EFINAL] = e_final
    out[O_Z1SQ] = z1sq
    out[O_USQ] = usq
    out[O_DUSQ] = dusq
    out[O_HMAX] = t1[R_H_MAX]
    out[O_T1_TRIP] = t1[R_TRIP]
    out[O_T1_MARGIN] = t1[R_MARGIN]
    out[O_Z1_0] = t1[R_Z1_0]
    out[O_Z2_0] = t1[R_Z2_0]
    out[O_Z2MAX] = z2max
    out[O_DC_FINAL] = law[L_DC_HAT]
    out[O_AP_REQ] = ap[AP_REQ]
    out[O_AP_V0] = ap_v0
    out[O_AP_DZ1MAX] = ap[AP_DZ1MAX]
    out[O_RESETS] = resets
    out[O_FROZEN] = frozen_count
    out[O_ADAPT] = adapt_count
    out[O_RATE_LIMITED] = limited_count
    out[O_NO_KKT] = no_kkt
    _online_excitation_out(out, on_state, on_informed, on_since)
    for i in range(4):
        out[O_THETA + i] = theta[i]
    out[O_EPS_N] = eps_n
    out[O_EPS_SUM] = eps_s
    out[O_EPS_SQ] = eps_q
    out[O_EPS_BLOCKS] = nblk
    out[O_EPS_BLOCKSQ] = blk_sq
    out[O_TRUTH + 0] = pstate[S_MASS]
    out[O_TRUTH + 1] = par[P_VISC]
    out[O_TRUTH + 2] = par[P_COUL]
    out[O_TRUTH + 3] = pstate[S_TRUTH_OFFSET]


@njit(cache=True, parallel=True)
def run_batch_kernel(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs,
                     terms, checks, gram, pe_grid, out, combos, ncombo):
    for b in prange(fp.shape[0]):
        _run_one(fp[b], ip[b], par[b], ripple[b], steps[b], sines[b], randoms[b],
                 breaks[b], coeffs[b], terms[b], checks[b], gram[b], pe_grid[b], out[b], combos, ncombo)


@njit(cache=True)
def run_batch_serial(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs,
                     terms, checks, gram, pe_grid, out, combos, ncombo):
    """``run_batch_kernel`` on the calling thread alone: for a worker process that owns one
    core, where numba's thread pool would only add its start and its idle spinning (and a
    pool started before a fork is not safe to use in the child)."""
    for b in range(fp.shape[0]):
        _run_one(fp[b], ip[b], par[b], ripple[b], steps[b], sines[b], randoms[b],
                 breaks[b], coeffs[b], terms[b], checks[b], gram[b], pe_grid[b], out[b], combos, ncombo)


def _refresh_caches() -> None:
    from motor_twin.batch import compiled_control
    from motor_twin.control import (compensation, estimator_step, law_step, online_excitation_step, projection,
                                    theorem1_step, trajectory_eval)
    from motor_twin.plant import (compile_cache, disturbance, electrical_step, layout, rigid_step,
                                  stiction_step, step)

    compile_cache.refresh_when_sources_change(
        "batch_kernel", [compile_cache, layout, disturbance, rigid_step, stiction_step, electrical_step, step,
                         projection, estimator_step, law_step, compensation, online_excitation_step, theorem1_step,
                         trajectory_eval, compiled_control,
                         sys.modules[__name__]])


_refresh_caches()
