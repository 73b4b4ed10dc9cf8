"""Sessions of the derived design to the arrays of its generated loop, and the run's results.

The numbers a session's loop starts from are read off the scalar controller the session
builds (``control/general/build.py``: bounds, initial estimates, gains, filters, Gamma), so
both paths start from one set of floats; the plant's are filled by ``plant/layout.py``. Each
distinct design (its generated text, hence its digest) gets one module holding its functions
and its loop (``kernel_derived.loop_source``), imported from the file named by that digest
(``batch/derived.module_from_file``) so that numba's disk cache serves every later process.
"""

from __future__ import annotations

import math

import numpy as np

from motor_twin.batch import kernel_derived as KD
from motor_twin.batch.derived import module_from_file
from motor_twin.control.general.build import build_general
from motor_twin.control.general.gradient import gradient_source
from motor_twin.control.general.rls import rls_source
from motor_twin.control.general.sampled import sampled_rows
from motor_twin.batch.rigid_theorem1_cells import apriori_cells, run_time_cells
from motor_twin.control.assumptions import design_delta_N, theorem1_coverage
from motor_twin.control.compensation import form_code
from motor_twin.control.projection import face_subsets
from motor_twin.control.robust import order_n_check_constants, order_n_theorem1, rigid_theorem1
from motor_twin.control.trajectory import PiecewiseCubic, default_trajectory, session_cycles
from motor_twin.control.trajectory_eval import KIND_PIECEWISE, KIND_SINUSOID
from motor_twin.plant.disturbance import RandomStream, random_filters
from motor_twin.plant.layout import (
    NPAR, NSTATE, P_COUL, P_KE, P_L, P_R, P_VISC, S_MASS, S_TRUTH_OFFSET, disturbance_rows, fill_par, ripple_rows)
from motor_twin.telemetry.recorder import COV_EVERY

_LOOPS: dict = {}         # (design, rows, direct) -> the compiled batch loop


def _loop(ctrl, rows, direct: bool):
    """The compiled batch loop of this controller's design (one module per design text)."""
    key = (ctrl.compiled.source.digest(), rows.source.digest(), direct)
    if key not in _LOOPS:
        _LOOPS[key] = _new_loop(ctrl, rows, direct)
    return _LOOPS[key]


def _new_loop(ctrl, rows, direct: bool):
    d = ctrl.compiled.derivation
    n, p = ctrl.n, len(ctrl.theta)
    supports = [[j for j, f in enumerate(row) if f != 0] for row in d.residual_F]
    flat = [j for sup in supports for j in sup]
    sources = [ctrl.compiled.source, rows.source, rls_source(p, rows.entries, len(flat) == len(set(flat))),
               gradient_source(p, rows.entries)]
    names = [name for src in sources for name in sorted(src.functions)]
    text = KD.module_text(sources, KD.loop_source(ctrl.compiled, rows, n, p, direct, names))
    module = module_from_file(text)
    if module is None:
        raise OSError("the derived design's loop module cannot be written to its cache directory")
    return module.mt_derived_batch


def _fill_trajectory(trajectory, fp, ip, breaks, coeffs, terms):
    if isinstance(trajectory, PiecewiseCubic):
        ip[KD.I_TRAJ_KIND] = KIND_PIECEWISE
        nb = len(trajectory.breaks)
        ip[KD.I_NBREAK] = nb
        breaks[:nb] = trajectory.break_array
        coeffs[:nb - 1] = trajectory.coeff_array
        fp[KD.F_TRAJ_END] = trajectory.end_position_m
    else:
        ip[KD.I_TRAJ_KIND] = KIND_SINUSOID
        t = trajectory.term_array
        ip[KD.I_NTERM] = len(t)
        terms[:len(t)] = t
        fp[KD.F_TRAJ_RAMP] = trajectory.ramp_s


def run_derived(items) -> list[dict]:
    """Run ``[(session, kind), ...]`` (derived design, kind diarc | iarc | darc) in the generated
    loop; per session: the metrics' sums, final estimates, true parameters, counters, the
    online monitor at the end (None without an estimator), Gamma at ``last_sampled_cycle``,
    and per sample the position and applied force (what the excitation of eq. (47) is
    replayed from), row 0's prediction error and whether the estimator adapted (1.0)."""
    groups: dict = {}
    built = []
    for i, (s, kind) in enumerate(items):
        trajectory = default_trajectory(s)
        ctrl = build_general(s, trajectory, kind)
        direct = kind == "darc"
        rows = sampled_rows(ctrl.compiled, s.period_s)
        loop = _loop(ctrl, rows, direct)
        built.append((s, kind, trajectory, ctrl, _a_priori(s, trajectory, kind)))
        groups.setdefault(id(loop), (loop, []))[1].append(i)
    results: list = [None] * len(items)
    for loop, members in groups.values():
        for i, row in zip(members, _run_group(loop, [built[i] for i in members])):
            results[i] = row
    return results


def _a_priori(session, trajectory, kind):
    """Theorem 1's a priori bound (29) as the scalar report takes it: over Omega and the state
    region of the compiled design at n = 3; at n = 2 the rigid motor's (control/apriori_rigid.py),
    which the report has only with a robust gain (ks2 > 0; else None)."""
    if session.motor.model == "electrical":
        return order_n_theorem1(session, trajectory, kind == "diarc")
    if session.controller.ks2 > 0:
        return rigid_theorem1(session, trajectory, kind == "diarc")
    return None


def last_sampled_cycle(n: int) -> int:
    """The last of n samples whose Gamma a scalar run's recorder keeps (one every COV_EVERY),
    the Gamma its health record reads: the loop leaves that one, for the same record."""
    return COV_EVERY * ((n - 1) // COV_EVERY) if n > 0 else 0


def tracking_metrics(r: dict) -> dict:
    """telemetry/metrics.py's tracking indexes from the loop's running sums."""
    n = r["n"]
    u_rms = math.sqrt(r["usq"] / n)
    du_rms = math.sqrt(r["dusq"] / (n - 1)) if n > 1 else 0.0
    return {"e_max_m": float(r["e_max"]), "e_final_max_m": float(r["e_final"]),
            "e_rms_m": math.sqrt(r["z1sq"] / n), "u_rms": u_rms, "c_u": du_rms / u_rms if u_rms > 0 else 0.0}


def _run_group(loop, members):
    B = len(members)
    n_of = [session_cycles(s, tr) for s, _, tr, *_ in members]
    p = max(len(c.theta) for _, _, _, c, _ in members)
    nch = max(c.n for _, _, _, c, _ in members)
    nb = max(len(tr.breaks) if isinstance(tr, PiecewiseCubic) else 1 for _, _, tr, *_ in members)
    nt = max(len(tr.term_array) if not isinstance(tr, PiecewiseCubic) else 1 for _, _, tr, *_ in members)
    nrip = max(1, max(len(ripple_rows(s.motor)) for s, *_ in members))
    nstep = max(1, max(sum(d.kind == "step" for d in s.motor.disturbances) for s, *_ in members))
    nsine = max(1, max(sum(d.kind == "sine" for d in s.motor.disturbances) for s, *_ in members))
    fp, ip = np.zeros((B, KD.NF)), np.zeros((B, KD.NI), dtype=np.int64)
    par = np.zeros((B, NPAR))
    ripple, steps, sines = np.zeros((B, nrip, 3)), np.zeros((B, nstep, 2)), np.zeros((B, nsine, 3))
    randoms = np.zeros((B, max(n_of)))
    breaks, coeffs, terms = np.zeros((B, nb)), np.zeros((B, max(nb - 1, 1), 4)), np.zeros((B, nt, 2))
    pv, nv, gam = np.zeros((B, 4, p)), np.zeros((B, 2, nch)), np.zeros((B, p, p))
    for b, ((s, kind, trajectory, ctrl, th1), n) in enumerate(zip(members, n_of)):
        m = s.motor
        fill_par(par[b], m, s.encoder)
        rip = ripple_rows(m)
        if rip:
            ripple[b, :len(rip)] = rip
        _, st, si = disturbance_rows(m)
        if st:
            steps[b, :len(st)] = st
        if si:
            sines[b, :len(si)] = si
        rands = random_filters(m, s.period_s)
        ip[b, KD.I_NRAND] = len(rands)
        if rands:
            randoms[b, :n - 1] = RandomStream(rands, s.seed).take(n - 1)
        _fill_trajectory(trajectory, fp[b], ip[b], breaks[b], coeffs[b], terms[b])
        ip[b, KD.I_N] = n
        ip[b, KD.I_GAMMA_AT] = last_sampled_cycle(n)
        if th1 is not None:
            fp[b, KD.F_AP_LAM], fp[b, KD.F_AP_EPS], fp[b, KD.F_AP_V0] = th1.lambda_v, th1.eps_v, th1.v0
            fp[b, KD.F_AP_C1M1] = th1.weights[0] * th1.inertia[0]
            fp[b, KD.F_AP_C2M2] = th1.weights[1] * th1.inertia[1]
        if s.motor.model == "electrical":
            fp[b, KD.F_AP_K0:KD.F_R_K1] = order_n_check_constants(th1)
        else:
            _fill_rigid_check(s, kind, fp[b], ip[b])
        tr = ctrl.track
        fp[b, KD.F_TS], fp[b, KD.F_RES], fp[b, KD.F_LIMIT] = s.period_s, s.encoder.resolution, ctrl.force_limit
        # the filters' gains as control/tracking.py and GeneralRegressor compute them
        fp[b, KD.F_C_TRACK] = 1.0 - math.exp(-2.0 * math.pi * s.controller.velocity_filter_hz * s.period_s)
        fp[b, KD.F_PREVIEW_S] = tr.preview_s
        fp[b, KD.F_LAST_CYCLE] = trajectory.last_cycle_start(n / s.rate_hz)
        nv[b, KD.W_GAMMA_D, :ctrl.n] = ctrl.gamma_d
        nv[b, KD.W_DC_MAX, :ctrl.n] = ctrl.dc_max
        pv[b, KD.V_THETA0, :len(ctrl.theta)] = ctrl.theta
        fp[b, KD.F_RHO0] = 1.0           # read by least squares only; keeps the loop's p / rho0 finite
        if kind == "darc":
            pv[b, KD.V_LO], pv[b, KD.V_HI] = ctrl.lo, ctrl.hi
            gam[b] = ctrl.gamma
            fp[b, KD.F_RATE_LIMIT] = ctrl.rate_limit
        else:
            e = ctrl.estimator
            pv[b, KD.V_LO], pv[b, KD.V_HI] = e.lo, e.hi
            gam[b] = e.gamma
            fp[b, KD.F_RATE_LIMIT], fp[b, KD.F_MIN_SPEED] = e.rate_limit, e.min_speed
            fp[b, KD.F_C_REG] = 1.0 - math.exp(-2.0 * math.pi * s.controller.estimator.filter_hz * s.period_s)
            on = e.online                 # the monitor's settings, as the scalar estimator holds them
            ip[b, KD.I_ON_HOP], fp[b, KD.F_ON_DECAY], fp[b, KD.F_KAPPA_P] = on.hop, on.decay, on.kappa_p
            pv[b, KD.V_WIDTH, :len(on.widths)] = on.widths
            if e.kind == "least_squares":
                ip[b, KD.I_EST] = KD.EST_LEAST_SQUARES
                fp[b, KD.F_ALPHA], fp[b, KD.F_RHO0], fp[b, KD.F_RHO1], fp[b, KD.F_RHOMAX] = (
                    e.alpha, e.rho0, e.rho1, e.rho_max)
            else:
                ip[b, KD.I_EST] = KD.EST_GRADIENT
    out = KD.empty_outputs(B, p)
    state = np.zeros((B, NSTATE))
    grid = KD.empty_grid(B, p, max(n // max(1, h) for n, h in zip(n_of, ip[:, KD.I_ON_HOP])))
    signals = np.zeros((B, max(n_of), KD.NSIG))      # per sample: kernel_derived.SIG_*
    combos, ncombo = face_subsets(p)
    loop(fp, ip, par, ripple, steps, sines, randoms, breaks, coeffs, terms, pv, nv, gam, out, state, combos,
         ncombo, grid, signals)
    rows = []
    for b, ((s, kind, _, ctrl, th1), n) in enumerate(zip(members, n_of)):
        o, st, pr = out[b], state[b], par[b]
        truth = [st[S_MASS], pr[P_VISC], pr[P_COUL], st[S_TRUTH_OFFSET]]
        if s.motor.model == "electrical":
            truth += [pr[P_L], pr[P_R], pr[P_KE]]
        k = len(ctrl.theta)
        g0 = KD.gamma_offset(k)
        rows.append({"n": n, "e_max": o[KD.O_EMAX], "e_final": o[KD.O_EFINAL], "z1sq": o[KD.O_Z1SQ],
                     "usq": o[KD.O_USQ], "dusq": o[KD.O_DUSQ], "theta": list(o[KD.O_THETA:KD.O_THETA + k]),
                     "truth": truth, "resets": int(o[KD.O_RESETS]), "frozen": int(o[KD.O_FROZEN]),
                     "rate_limited": int(o[KD.O_RATE_LIMITED]), "no_kkt": int(o[KD.O_NO_KKT]),
                     "adapted": int(o[KD.O_ADAPT]), "theorem1": _theorem1_cells(s, th1, o, k),
                     "names": list(ctrl.parameter_names), "online": _online(ctrl, o, k, n, grid[b]),
                     "gamma": o[g0:g0 + k * k].reshape(k, k).copy(),
                     "position": signals[b, :n, KD.SIG_POSITION], "force_applied": signals[b, :n, KD.SIG_FORCE],
                     "eps": signals[b, :n, KD.SIG_EPS], "adapting": signals[b, :n, KD.SIG_ADAPTING]})
    return rows


def _fill_rigid_check(session, kind, fp, ip):
    """The rigid check's settings (kernel_derived.F_R_*, I_R_*), from the session's controller
    and motor as the hand kernel's are (batch/pack.py): the same gains, bounds and form."""
    c, m = session.controller, session.motor
    fp[KD.F_R_K1], fp[KD.F_R_K2], fp[KD.F_R_KS2] = c.k1, c.k2, c.ks2
    fp[KD.F_R_FAST] = c.dc_max if kind == "diarc" else 0.0
    fp[KD.F_R_DIST], fp[KD.F_R_FVEL] = design_delta_N(session), m.friction_velocity
    lo, hi = c.bounds.as_lists()
    fp[KD.F_R_LO:KD.F_R_LO + 4] = lo
    fp[KD.F_R_HI:KD.F_R_HI + 4] = hi
    ip[KD.I_R_COMP] = form_code(c.compensation)
    ip[KD.I_R_SHAPE] = 0 if m.friction_shape == "tanh" else 1


def _online(ctrl, o, p: int, n: int, grid) -> dict | None:
    """The online monitor at the end of the run (None without an estimator, as DARC): the
    weak count, informed and since per parameter, and the kept sums at each fold."""
    e = getattr(ctrl, "estimator", None)
    if e is None or e.online is None or n == 0:
        return None
    base = KD.O_THETA + p
    return {"weak": float(o[base]), "informed": list(o[base + 1:base + 1 + p]),
            "since": list(o[base + 1 + p:base + 1 + 2 * p]), "kappa_p": e.online.kappa_p,
            "hop": e.online.hop, "grid": grid[:n // e.online.hop + 1]}


def _theorem1_cells(session, th1, o, p: int) -> dict:
    """The t1_* (and at n = 2 the t1ap_*) cells of a sweep row: the rigid motor's as the hand
    kernel's rows have them, the electrical motor's from V with z1, z2, z3."""
    if session.motor.model != "electrical":
        return _rigid_theorem1_cells(session, th1, o, p)
    return _order_n_theorem1_cells(session, th1, o, p)


def _rigid_theorem1_cells(session, th1, o, p: int) -> dict:
    """control/robust._rigid_report and _apriori_check at n = 2 from the loop's running values
    (nothing without a robust gain, as the scalar report has none)."""
    c = session.controller
    if c.ks2 <= 0:
        return {}
    x = KD.extra_base(p)
    z1_max = o[KD.O_EMAX]
    cells = run_time_cells(c, o[x + KD.X_HMAX], o[x + KD.X_Z1_0], o[x + KD.X_Z2_0], o[x + KD.X_T1_TRIP],
                           o[x + KD.X_T1_MARGIN], z1_max, o[KD.O_Z2MAX], session.period_s)
    cells["t1_covered"], cells["t1_not_covered_because"] = theorem1_coverage(session, 2)
    return cells | apriori_cells(th1, o[x + KD.X_AP_REQ], z1_max, o[x + KD.X_AP_DZ1MAX])


def _order_n_theorem1_cells(session, th1, o, p: int) -> dict:
    """The t1_* cells of a sweep row at n = 3, as control/robust._order_n_report builds them
    from the recorded z1, z2, z3 (here the loop's maxima and its run-time check of (29))."""
    z1_max, z2_max = float(o[KD.O_EMAX]), float(o[KD.O_Z2MAX])
    covered, why = theorem1_coverage(session, 3)
    cells = {"t1_covered": bool(covered), "t1_not_covered_because": why, "t1_z1_max_m": z1_max,
             "t1_z2_max_m_s": z2_max}
    if th1.lambda_v <= 0 or not math.isfinite(th1.eps_v):             # (28) fails: no bound
        return cells | {"t1_z1_bound_m": math.inf, "t1_z2_bound_m_s": math.inf, "t1_within_bound": False,
                        "t1_tripped_at_s": math.nan, "t1_margin": math.nan}
    top = float(o[KD.O_AP_TOP])
    c1m1, c2m2 = th1.weights[0] * th1.inertia[0], th1.weights[1] * th1.inertia[1]
    x = KD.extra_base(p)
    trip, margin = float(o[x + KD.X_AP_TRIP]), float(o[x + KD.X_AP_MARGIN])
    return cells | {"t1_z1_bound_m": float(np.sqrt(2.0 * top / c1m1)), "t1_z2_bound_m_s": float(np.sqrt(2.0 * top / c2m2)),
                    "t1_within_bound": bool(o[KD.O_AP_WITHIN]),
                    "t1_tripped_at_s": trip if trip >= 0.0 else math.nan,
                    "t1_margin": margin if math.isfinite(margin) else math.nan}

