"""Persistent excitation of the filtered regressor, eq. (47), measured over windows.

Theorem 2 asks for int_t^{t+T} Omega Omega' dtau >= kappa_p I. For the motor the filtered
regressor is phi_f = [a_f, v_f, Sf(v)_f, -1] (control/estimator.py, the filters of eq. 34).
Its columns have very different scales (m/s^2 against 1), so the Gram matrix is normalised
by its diagonal first (the correlation matrix of the columns, eigenvalues in [0, p]): its
smallest eigenvalue says how well the data separates the parameters, whatever their units,
and its condition number how ill-posed the least squares problem is over the window.

Windows: one trajectory cycle (a back-and-forth move with both dwells) and one move (the
samples of one sign of the desired velocity). Within one move Sf(v) is nearly constant and
the Coulomb and offset columns nearly collinear; they separate at reversals.

The Gram sums are kept cumulatively at the window boundaries (``checkpoints``): the scalar
run replays the regressor filters over its recorded position and applied force
(``gram_sums``), the batch kernel accumulates the same sums as it runs. The replay reads
the run chunk by chunk, carrying the filters' state and the running sum from one chunk to
the next, so a day's soak (``Recorder.chunks``) and a short run (its whole run as the one
chunk, ``scalar_excitation``) go through the same lines. (The replay is plain Python: no
scipy import inside a run, which would release objects of a caller's ``gc.freeze``.)
"""

from __future__ import annotations

import math

import numpy as np

from motor_twin.control.estimator import MotorRegressor
from motor_twin.control.trajectory import PiecewiseCubic, Sinusoid
from motor_twin.plant.smooth_sign import smooth_sign

PAIRS = [(i, j) for i in range(4) for j in range(i, 4)]     # upper triangle, row-major (10)
BLOCK = 1 << 16      # samples of desired velocity evaluated at a time (memory: a block, not the run)


def windows(trajectory, n: int, ts: float) -> dict[str, list[tuple[int, int]]]:
    """Sample ranges [start, stop) of complete cycles and complete moves within n samples.

    The moves are found block by block (the sign of the desired velocity, with the open
    move carried from one block to the next): bounded memory for a day's run."""
    cycles: list[tuple[int, int]] = []
    if isinstance(trajectory, PiecewiseCubic):
        starts = list(trajectory.cycle_starts_s) + [trajectory.duration_s]
        for a, b in zip(starts, starts[1:]):
            if b <= n * ts + 1e-9:
                cycles.append((int(math.ceil(a / ts - 1e-9)), min(n, int(math.ceil(b / ts - 1e-9)))))
    elif isinstance(trajectory, Sinusoid):
        period = trajectory.ramp_s
        a = trajectory.ramp_s
        while a + period <= n * ts + 1e-9:
            cycles.append((int(math.ceil(a / ts - 1e-9)), min(n, int(math.ceil((a + period) / ts - 1e-9)))))
            a += period
    moves: list[tuple[int, int]] = []
    sign_prev, begun = 0.0, 0            # sign of sample start - 1 (0 before the run), where its run began
    for start in range(0, n, BLOCK):
        t = np.arange(start, min(n, start + BLOCK)) * ts
        vd = np.array([trajectory.at(float(tk))[1] for tk in t])
        sign = np.sign(np.where(np.abs(vd) > 1e-12, vd, 0.0))
        for k in np.flatnonzero(sign != np.concatenate(([sign_prev], sign[:-1]))) + start:
            if sign_prev != 0 and begun > 0:     # complete: it began and ended inside the run
                moves.append((begun, int(k)))
            sign_prev, begun = sign[k - start], int(k)
    return {"cycle": [w for w in cycles if w[1] > w[0]], "move": moves}


def checkpoints(wins: dict[str, list[tuple[int, int]]]) -> np.ndarray:
    return np.array(sorted({k for ws in wins.values() for w in ws for k in w}), dtype=np.int64)


def motor_regressor(session) -> MotorRegressor:
    """The loop's own regressor filters (eq. 34), at rest, for a replay."""
    return MotorRegressor(session.period_s, session.controller.estimator.filter_hz,
                          smooth_sign(session.motor.friction_shape, session.motor.friction_velocity))


def filtered_regressor(reg: MotorRegressor, positions_m, forces_N, min_speed: float | None = None):
    """phi_f at every sample (n x 4): ``reg`` (``motor_regressor``) replayed over the
    recorded position and applied force, so the same floats as the loop's. The filters
    keep their state in ``reg``: the next chunk of the run continues where this one ended.
    With ``min_speed``, also the estimator's gate at each sample (ready and |v_f| >= it)."""
    xs, fs = np.asarray(positions_m, dtype=float).tolist(), np.asarray(forces_N, dtype=float).tolist()
    phi = np.empty((len(xs), 4))
    gate = np.zeros(len(xs), dtype=bool)
    update = reg.update
    for k, (x, f) in enumerate(zip(xs, fs)):
        update(x, f)
        phi[k] = reg.phi
        gate[k] = reg.ready and reg.speed >= (min_speed or 0.0)
    return phi if min_speed is None else (phi, gate)


def gram_sums(session, chunks, checks: np.ndarray, sliding=None) -> np.ndarray:
    """Cumulative sums of phi_f phi_f' (upper triangle) before each checkpoint sample.

    ``chunks``: (start row, {"position_m", "force_applied_N": values}) over the run in
    order (``Recorder.chunks``, or the whole run as one). The filters and the running sum
    carry across chunks, and each chunk's sum starts from the one before (a sequential
    cumsum): the sums are the whole run's to the bit. ``sliding`` (a
    ``persistent_excitation.SlidingExcitation``) is fed, in the same pass, the sums over
    the samples the estimator's gate let through, at every hop of its grid."""
    reg = motor_regressor(session)
    checks = np.asarray(checks, dtype=np.int64)
    out = np.zeros((len(checks), 10))
    total, stop = np.zeros(10), 0
    min_speed = session.controller.estimator.min_speed
    for start, cols in chunks:
        phi, gate = filtered_regressor(reg, cols["position_m"], cols["force_applied_N"], min_speed)
        prods = np.stack([phi[:, i] * phi[:, j] for i, j in PAIRS], axis=1)
        # the integral of Omega Omega' in (47), as a running sum: cum[i] = rows before start + i
        cum = np.cumsum(np.vstack([total[None, :], prods]), axis=0)
        stop = start + len(phi)
        here = (checks >= start) & (checks <= stop)
        out[here] = cum[checks[here] - start]
        total = cum[-1]
        if sliding is not None:
            sliding.add(prods, gate)
    out[checks > stop] = total
    if sliding is not None:
        sliding.finish()
    return out


def _whole_run(positions_m, forces_N):
    """Whole-run arrays as the one chunk of ``gram_sums``."""
    return [(0, {"position_m": positions_m, "force_applied_N": forces_N})]


def _gram(v: np.ndarray) -> np.ndarray:
    g = np.empty((4, 4))
    for m, (i, j) in enumerate(PAIRS):
        g[i, j] = g[j, i] = v[m]
    return g


def window_values(wins, checks: np.ndarray, sums: np.ndarray, ts: float) -> dict:
    """Per window kind, one (start, stop, lambda_min, cond, kappa_p) per window: the smallest
    eigenvalue and condition number of the column-normalised Gram matrix, and kappa_p of (47)
    (smallest eigenvalue of the plain integral). The windows of a kind go to LAPACK as one
    stack (a batch of sessions has thousands: one call each cost more than the eigenvalues);
    each matrix gets the same operations, so the same floats, as alone."""
    index = {int(k): i for i, k in enumerate(checks)}
    out = {}
    for kind, ws in wins.items():
        if not ws:
            out[kind] = []
            continue
        ia = np.array([index[a] for a, _ in ws])
        ib = np.array([index[b] for _, b in ws])
        g = _grams(sums[ib] - sums[ia]) * ts
        d = np.sqrt(np.clip(np.diagonal(g, axis1=1, axis2=2), 1e-300, None))
        ev = np.linalg.eigvalsh(g / (d[:, :, None] * d[:, None, :]))
        plain = np.linalg.eigvalsh(g)[:, 0]
        rows = []
        for w, (a, b) in enumerate(ws):
            lo, hi = max(float(ev[w, 0]), 0.0), float(ev[w, -1])
            rows.append((a, b, lo, hi / lo if lo > 0 else math.inf, float(plain[w])))
        out[kind] = rows
    return out


def _grams(v: np.ndarray) -> np.ndarray:
    """``_gram`` of each row of v (m x 10): m symmetric 4 x 4 matrices."""
    g = np.empty((len(v), 4, 4))
    for m, (i, j) in enumerate(PAIRS):
        g[:, i, j] = g[:, j, i] = v[:, m]
    return g


def excitation_report(wins, checks: np.ndarray, sums: np.ndarray, ts: float) -> dict:
    """Per window kind: the smallest eigenvalue and the largest condition number of the
    column-normalised Gram matrix over the windows (the worst window), and kappa_p of (47)
    of the window with the smallest eigenvalue; NaN without windows."""
    report = {}
    for kind, rows in window_values(wins, checks, sums, ts).items():
        report[f"{kind}_windows"] = len(rows)
        if rows:
            worst = min(rows, key=lambda r: r[2])
            report[f"{kind}_lambda_min"] = worst[2]
            report[f"{kind}_cond"] = max(r[3] for r in rows)
            report[f"{kind}_kappa_p"] = worst[4]
        else:
            report[f"{kind}_lambda_min"] = report[f"{kind}_cond"] = report[f"{kind}_kappa_p"] = math.nan
    return report


def excitation_reports(wins, checks: np.ndarray, sums: np.ndarray, ts) -> list[dict]:
    """``excitation_report`` of B runs that share their windows (the same trajectory, rate and
    length), at once: ``sums`` B x checkpoints x 10, ``ts`` one period per run. The windows of
    every run go to LAPACK as one stack, and each matrix gets ``excitation_report``'s
    operations, so each run gets the same floats as alone; a run whose sums are not all finite
    goes through ``excitation_report`` itself (its comparisons with NaN keep that order)."""
    sums = np.asarray(sums, dtype=float)
    ts = np.asarray(ts, dtype=float)
    count = len(sums)
    finite = np.isfinite(sums.reshape(count, -1)).all(axis=1)
    clean = np.where(finite[:, None, None], sums, 0.0)
    index = {int(k): i for i, k in enumerate(checks)}
    reports: list[dict] = [{} for _ in range(count)]
    for kind, ws in wins.items():
        if not ws:
            for rep in reports:
                rep[f"{kind}_windows"] = 0
                rep[f"{kind}_lambda_min"] = rep[f"{kind}_cond"] = rep[f"{kind}_kappa_p"] = math.nan
            continue
        ia = np.array([index[a] for a, _ in ws])
        ib = np.array([index[b] for _, b in ws])
        v = clean[:, ib] - clean[:, ia]
        g = _grams(v.reshape(-1, 10)).reshape(count, len(ws), 4, 4) * ts[:, None, None, None]
        d = np.sqrt(np.clip(np.diagonal(g, axis1=2, axis2=3), 1e-300, None))
        ev = np.linalg.eigvalsh(g / (d[..., :, None] * d[..., None, :]))
        plain = np.linalg.eigvalsh(g)[..., 0]
        lo = np.where(0.0 > ev[..., 0], 0.0, ev[..., 0])        # max(lambda_min, 0.0) as window_values
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = np.where(lo > 0, ev[..., -1] / lo, math.inf)
        worst = np.argmin(lo, axis=1)                            # the first of equal minima, as min()
        top = cond.max(axis=1)
        for b, rep in enumerate(reports):
            w = worst[b]
            rep[f"{kind}_windows"] = len(ws)
            rep[f"{kind}_lambda_min"] = float(lo[b, w])
            rep[f"{kind}_cond"] = float(top[b])
            rep[f"{kind}_kappa_p"] = float(plain[b, w])
    for b in np.flatnonzero(~finite):
        reports[b] = excitation_report(wins, checks, sums[b], float(ts[b]))
    return reports


_WINDOWS: dict = {}


def session_windows(session, trajectory, n: int):
    """``windows`` and their ``checkpoints`` for a session's trajectory, computed once per
    distinct trajectory section, duration, rate and length (a trajectory is a function of
    its config)."""
    key = (session.trajectory, session.duration_s, session.rate_hz, n)
    if key not in _WINDOWS:
        if len(_WINDOWS) > 256:
            _WINDOWS.clear()
        wins = windows(trajectory, n, session.period_s)
        _WINDOWS[key] = (wins, checkpoints(wins))
    return _WINDOWS[key]


def scalar_excitation(session, trajectory, positions_m, forces_N) -> dict:
    """The excitation section of a scalar run's report, from its recorded signals."""
    return excitation_chunked(session, trajectory, len(positions_m), _whole_run(positions_m, forces_N))


def excitation_chunked(session, trajectory, n: int, chunks) -> dict:
    """The excitation section of a run of n samples read chunk by chunk (``gram_sums``):
    the per-cycle and per-move windows, and the verdict of (47) over sliding windows
    (control/persistent_excitation.py) beside them."""
    from motor_twin.control.persistent_excitation import SlidingExcitation

    wins, checks = session_windows(session, trajectory, n)
    sliding = SlidingExcitation(session)
    report = excitation_report(wins, checks, gram_sums(session, chunks, checks, sliding), session.period_s)
    return report | sliding.report()


def excitation_series_chunked(session, trajectory, n: int, chunks) -> dict:
    """Per window kind, arrays (stop sample, lambda_min, cond) for a plot over a run of n
    samples read chunk by chunk (``gram_sums``)."""
    wins, checks = session_windows(session, trajectory, n)
    sums = gram_sums(session, chunks, checks)
    return {kind: (np.array([r[1] for r in rows], dtype=np.int64), np.array([r[2] for r in rows]),
                   np.array([r[3] for r in rows]))
            for kind, rows in window_values(wins, checks, sums, session.period_s).items()}
