"""The batch engine: many in-process sessions at once, one flat result row per session.

``run_many(items)`` takes ``[(session, kind), ...]`` and returns one row each (a dict of
plain values, the columns of a sweep's Parquet table). Sessions the kernel supports
(``pack.supported``) run together in one compiled call, spread over ``threads`` cores
(``threads=1``: on the calling thread alone, numba's thread pool never started);
the rest run one by one in the scalar reference loop, which also gives the row of any single
session (``scalar_row``) for comparison. That loop (``runtime.session.run_session``) lives a
floor above this one, so the caller hands it in (``scalar``): the engine never imports it.

Both paths produce the same row from the same quantities: the report's metrics
(telemetry/metrics.py), final estimates and their errors, the Theorem 1 section
(control/robust.py) and the excitation of eq. (47) (control/excitation.py).
"""

from __future__ import annotations

import math

import numpy as np

from motor_twin.batch.rigid_theorem1_cells import apriori_cells, run_time_cells
from motor_twin.config import ELECTRICAL_NAMES, PARAMETER_NAMES
from motor_twin.control.assumptions import theorem1_coverage
from motor_twin.control.excitation import excitation_chunked, excitation_reports
from motor_twin.control.online_excitation import VERDICT_KEYS
from motor_twin.control.persistent_excitation import SlidingExcitation
from motor_twin.control.projection import NO_KKT_MESSAGE

ROW_METRICS = ("e_max_m", "e_final_max_m", "e_rms_m", "u_rms", "c_u")
ROW_THEOREM1 = ("h_max_N", "eps_c_W", "z1_bound_m", "z2_bound_m_s", "z1_max_m", "z2_max_m_s", "within_bound",
                "tripped_at_s", "margin")
ROW_APRIORI = ("lambda_v_1_s", "eps_v_W", "z1_bound_m", "within_bound", "bound_m", "region_closes")
ROW_PE = ("cycle_lambda_min", "cycle_cond", "cycle_kappa_p", "move_lambda_min", "move_cond", "move_kappa_p",
          "persistently_exciting", "kappa_min", "kappa_p", "window_s", "weakest_direction", "weak_directions")


ROW_PARAMETERS = PARAMETER_NAMES + ELECTRICAL_NAMES   # the electrical motor's three after the rigid four


def row_columns() -> list[str]:
    cols = ["controller", "engine", *ROW_METRICS]
    for name in ROW_PARAMETERS:
        cols += [f"{name}_final", f"{name}_true", f"{name}_err_pct"]
    cols += ["t1_covered", "t1_not_covered_because"] + [f"t1_{k}" for k in ROW_THEOREM1] + [f"t1ap_{k}" for k in ROW_APRIORI]
    cols += [f"pe_{k}" for k in ROW_PE]
    cols += ["pe_online_weak_directions", "pe_online_uninformed"]
    for name in ROW_PARAMETERS:
        cols += [f"{name}_informed", f"{name}_uninformed_since_s"]
    return cols


def _parameter_cells(row, names, true, final, err):
    for name, tv, fv, ev in zip(names, true, final, err):
        row[f"{name}_final"], row[f"{name}_true"], row[f"{name}_err_pct"] = float(fv), float(tv), float(ev)


def _empty_row(kind, engine):
    row = {c: math.nan for c in row_columns()}
    row["controller"], row["engine"] = kind, engine
    row["t1_within_bound"] = None
    row["t1_covered"] = None
    row["t1_not_covered_because"] = None
    row["t1ap_within_bound"] = None
    row["t1ap_region_closes"] = None
    row["pe_persistently_exciting"] = None
    row["pe_weakest_direction"] = None
    row["pe_weak_directions"] = None
    row["pe_online_uninformed"] = None
    return row


def scalar_row(session, kind: str, result=None, scalar=None) -> dict:
    """The row of one session from the scalar reference loop (in-process drive): ``result``,
    that run's RunResult when it has run already, else ``scalar(session, kind)`` runs it."""
    if result is None:
        result = _scalar_loop(scalar)(session, kind)
    rep = result.report
    row = _empty_row(kind, "scalar")
    row.update({k: rep["metrics"][k] for k in ROW_METRICS})
    p = rep.get("parameters")
    if p:
        _parameter_cells(row, p["names"], p["true"], p["final"], p["error_pct"])
    rob = rep.get("robust") or {}
    for k in ROW_THEOREM1:
        if k in rob:
            row[f"t1_{k}"] = math.nan if rob[k] is None else rob[k]
    if "theorem1" in rob:
        row["t1_covered"] = bool(rob["theorem1"]["covered"])
        row["t1_not_covered_because"] = rob["theorem1"]["not_covered_because"]
    ap = rob.get("a_priori") or {}
    for k in ROW_APRIORI:
        if k in ap:
            row[f"t1ap_{k}"] = bool(ap[k]) if k in ("within_bound", "region_closes") else float(ap[k])
    exc = rep.get("excitation") or {}
    row.update(_pe_cells(exc))
    online = exc.get("online")
    if online:
        names = list(online["informed"])
        since = online["uninformed_since_s"]
        row.update(_online_cells(names, online["weak_directions"], [online["informed"][n] for n in names],
                                 [math.nan if since[n] is None else since[n] for n in names],
                                 online["kappa_p"]))
    return row


def _online_cells(names, weak, informed, since, kappa_p) -> dict:
    """The cells of the estimator's online excitation monitor at the end of the run
    (control/online_excitation.py): the weak-direction count, the parameters it left
    uninformed (joined by "; "), per parameter informed (N^2 s) and since when it was not (s;
    NaN while informed)."""
    cells = {"pe_online_weak_directions": float(weak),
             "pe_online_uninformed": "; ".join(n for n, v in zip(names, informed) if v < kappa_p)}
    for n, v, t in zip(names, informed, since):
        cells[f"{n}_informed"], cells[f"{n}_uninformed_since_s"] = float(v), float(t)
    return cells


def _pe_cells(exc: dict) -> dict:
    """The pe_* cells of an excitation section (a direction as its parameters joined by +,
    several directions by "; ")."""
    cells = {}
    for k in ROW_PE:
        if k in exc:
            v = exc[k]
            if k == "weakest_direction" and v is not None:
                v = "+".join(v)
            elif k == "weak_directions":
                v = "; ".join("+".join(d) for d in v)
            cells[f"pe_{k}"] = v
    return cells


def _batch_rows(items, threads: int | None, outputs: list | None = None) -> list[dict]:
    from motor_twin.batch import kernel as K
    from motor_twin.batch.pack import Packed
    from motor_twin.control.excitation import PAIRS  # noqa: F401  (layout of the Gram sums)
    from motor_twin.telemetry.metrics import parameter_errors

    packed = Packed(items)
    if threads and threads > 1:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    packed.run(serial=threads == 1)
    if (packed.out[:, K.O_NO_KKT] > 0).any():      # the scalar loop raises the same at that sample
        raise ArithmeticError(NO_KKT_MESSAGE)
    if outputs is not None:
        outputs.extend(packed.out[b].copy() for b in range(len(items)))
    excitation = _excitation_cells(items, packed)
    rows = []
    for b, ((s, kind), (n, trajectory, wins, checks)) in enumerate(zip(items, packed.parts)):
        o = packed.out[b]
        row = _empty_row(kind, "batch")
        u_rms = math.sqrt(o[K.O_USQ] / n)
        du_rms = math.sqrt(o[K.O_DUSQ] / (n - 1)) if n > 1 else 0.0
        row.update({"e_max_m": o[K.O_EMAX], "e_final_max_m": o[K.O_EFINAL],
                    "e_rms_m": math.sqrt(o[K.O_Z1SQ] / n), "u_rms": u_rms,
                    "c_u": du_rms / u_rms if u_rms > 0 else 0.0})
        if kind != "pid":
            c = s.controller
            lo, hi = c.bounds.as_lists()
            truth = o[K.O_TRUTH:K.O_TRUTH + 4]
            final = o[K.O_THETA:K.O_THETA + 4]
            p = parameter_errors(PARAMETER_NAMES, truth, final, [h - l for l, h in zip(lo, hi)])
            _parameter_cells(row, p["names"], p["true"], p["final"], p["error_pct"])
            if c.ks2 > 0:
                row.update(run_time_cells(c, o[K.O_HMAX], o[K.O_Z1_0], o[K.O_Z2_0], o[K.O_T1_TRIP],
                                          o[K.O_T1_MARGIN], o[K.O_EMAX], o[K.O_Z2MAX], s.period_s))
                row["t1_covered"], row["t1_not_covered_because"] = theorem1_coverage(s, 2)
            if packed.apriori[b] is not None:
                row.update(apriori_cells(packed.apriori[b], o[K.O_AP_REQ], o[K.O_EMAX], o[K.O_AP_DZ1MAX]))
            if kind in ("diarc", "iarc"):
                row.update(_online_cells(PARAMETER_NAMES, o[K.O_ON_WEAK], o[K.O_INFORMED:K.O_INFORMED + 4],
                                         o[K.O_UNINFORMED_SINCE:K.O_UNINFORMED_SINCE + 4],
                                         c.estimator.kappa_p))
        row.update(excitation[b])
        rows.append(row)
    return rows


def _excitation_cells(items, packed) -> list[dict]:
    """The pe_* cells of every session of a batch, from the Gram sums the kernel kept: the
    per-cycle and per-move windows and the sliding verdict of (47)."""
    windows: dict = {}                  # sessions that share their windows (the same object, cached)
    for b, (_, _, wins, checks) in enumerate(packed.parts):
        windows.setdefault(id(checks), (wins, checks, []))[2].append(b)
    reports: list = [None] * len(items)
    for wins, checks, idx in windows.values():
        for b, rep in zip(idx, excitation_reports(wins, checks, packed.gram[idx, :len(checks)],
                                                  [items[b][0].period_s for b in idx])):
            reports[b] = rep
    slidings = [SlidingExcitation(s) for s, _ in items]
    SlidingExcitation.push_grids(slidings, [packed.pe_grid[b, :packed.pe_points[b]] for b in range(len(items))])
    return [_pe_cells(rep | sliding.report()) for rep, sliding in zip(reports, slidings)]


def _derived_rows(items, chunk: int = 64, outputs: list | None = None) -> list[dict]:
    """Rows of the derived design's sessions (the electrical motor, and the rigid motor under
    ``controller.design: general``) from its generated loop
    (batch/pack_derived.py), ``chunk`` sessions at a time (each leaves its position and
    applied force per sample, from which the excitation of eq. (47) is replayed as the
    scalar report replays it from its recording). ``outputs``: also each session's
    ``derived_output``, in order."""
    from motor_twin.batch.pack_derived import run_derived, tracking_metrics
    from motor_twin.control.trajectory import default_trajectory
    from motor_twin.telemetry.metrics import parameter_errors

    rows = []
    for start in range(0, len(items), chunk):
        part = items[start:start + chunk]
        results = run_derived(part)
        if any(r["no_kkt"] > 0 for r in results):    # the scalar loop raises the same at that sample
            raise ArithmeticError(NO_KKT_MESSAGE)
        for (s, kind), r in zip(part, results):
            row = _empty_row(kind, "batch")
            row.update(tracking_metrics(r))
            names = r["names"]
            lo, hi = s.controller.bounds.as_lists(tuple(names))
            p = parameter_errors(names, r["truth"], r["theta"], [h - l for l, h in zip(lo, hi)])
            _parameter_cells(row, p["names"], p["true"], p["final"], p["error_pct"])
            row.update(r["theorem1"])
            exc = {}
            n = r["n"]
            if n > 2:
                exc = excitation_chunked(s, default_trajectory(s), n, [
                    (0, {"position_m": r["position"], "force_applied_N": r["force_applied"]})])
            online = r["online"]
            if online is not None:
                exc |= _verdict_over_all_parameters(s, names, online)
                row.update(_online_cells(names, online["weak"], online["informed"], online["since"],
                                         online["kappa_p"]))
            row.update(_pe_cells(exc))
            rows.append(row)
            if outputs is not None:
                outputs.append(derived_output(r, row))
    return rows


def derived_output(result: dict, row: dict) -> dict:
    """What a health record reads off one run of the derived loop: its parameters by name
    (final, true), the tracking metrics of its row, the online monitor at the end, Gamma at
    the recorder's last sample and each sample's prediction error and adapting flag (copies:
    the loop's per-sample arrays of the whole chunk are not kept alive by them)."""
    online = result["online"]
    return {"n": result["n"], "names": list(result["names"]), "theta": list(result["theta"]),
            "truth": list(result["truth"]), "e_rms_m": row["e_rms_m"], "e_final_max_m": row["e_final_max_m"],
            "online": None if online is None else {k: online[k] for k in ("informed", "since", "kappa_p")},
            "gamma": result["gamma"], "eps": result["eps"].copy(), "adapting": result["adapting"] > 0.5}


def _verdict_over_all_parameters(session, names, online) -> dict:
    """The sliding verdict of (47) over the monitor's kept sums, every parameter the derived
    design estimates (OnlineExcitation.sliding, fed the same grid)."""
    from motor_twin.control.online_excitation import HOPS_PER_WINDOW

    sliding = SlidingExcitation(session, names)
    sliding.hop, sliding.hops = online["hop"], HOPS_PER_WINDOW
    for cumulative in online["grid"]:
        sliding.push(cumulative)
    rep = sliding.report()
    return {k: rep[k] for k in VERDICT_KEYS if k in rep}


def _scalar_loop(scalar):
    if scalar is None:
        raise ValueError("a session the batch kernel does not run needs the scalar reference loop: "
                         "pass scalar=motor_twin.runtime.session.run_session")
    return scalar


def run_many(items, threads: int | None = None, batch: bool = True, raw: list | None = None,
             scalar=None) -> list[dict]:
    """Rows for ``[(session, kind), ...]`` in order; kernel where supported (``batch``), the
    others through ``scalar(session, kind) -> RunResult`` (the scalar reference loop).
    ``raw``, a list: also each run's own output, ("batch", the kernel's output row),
    ("derived", the derived loop's ``derived_output``) or ("scalar", its RunResult), in order
    (what a health record is built from)."""
    from motor_twin.batch.pack import runs_derived, supported

    rows: list[dict | None] = [None] * len(items)
    outs: list = [None] * len(items)
    compiled = [i for i, (s, k) in enumerate(items) if batch and supported(s, k) is None]
    derived = [i for i in compiled if runs_derived(*items[i])]
    fast = [i for i in compiled if not runs_derived(*items[i])]
    if derived:
        derived_out: list | None = [] if raw is not None else None
        for j, (i, row) in enumerate(zip(derived, _derived_rows([items[i] for i in derived], outputs=derived_out))):
            rows[i] = row
            if derived_out is not None:
                outs[i] = ("derived", derived_out[j])
    if fast:
        kernel_out: list | None = [] if raw is not None else None
        for j, (i, row) in enumerate(zip(fast, _batch_rows([items[i] for i in fast], threads, kernel_out))):
            rows[i] = row
            if kernel_out is not None:
                outs[i] = ("batch", kernel_out[j])
    for i, (s, k) in enumerate(items):
        if rows[i] is None:
            result = _scalar_loop(scalar)(s, k)
            rows[i] = scalar_row(s, k, result)
            outs[i] = ("scalar", result)
    if raw is not None:
        raw[:] = outs
    return rows


def compare_rows(a: dict, b: dict, rel: float = 0.01) -> list[str]:
    """The numeric cells where two rows differ by more than ``rel`` (relative)."""
    bad = []
    for k, va in a.items():
        vb = b.get(k)
        if isinstance(va, float) and isinstance(vb, float):
            if math.isnan(va) and math.isnan(vb):
                continue
            if not np.isclose(va, vb, rtol=rel, atol=0.0):
                bad.append(f"{k}: {va!r} vs {vb!r}")
        elif k not in ("engine",) and va != vb:
            bad.append(f"{k}: {va!r} vs {vb!r}")
    return bad
