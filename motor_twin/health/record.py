"""The health record of one session: who (the axis), when, what ran, how well it tracked,
what it estimated (with a standard error and whether the session excited it), and the
conditions that move friction (speed, temperature).

``Record`` and ``Estimate`` are plain dataclasses (the store's rows, docs/health.md);
``from_run`` builds a record from what a finished scalar run reports (its report and
recorder: nothing in the loop is added for it), the life simulator and a sweep build the same
from the batch engine's outputs (``life.record_of``: the kernel's, or the derived loop's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from motor_twin.health import confidence as cf

SPEED_SAMPLES = 20000        # samples of the commanded speed at most (its rms and peak)


@dataclass
class Estimate:
    name: str
    value: float
    se: float                 # standard error, the parameter's unit; NaN: no covariance
    identified: bool          # the session excited this parameter (eq. 47, per direction)
    share: float              # best unexplained share of its regressor column over the windows
    true: float = math.nan    # known only for a simulated plant
    # what the estimator's own recent window (47) said at the end of the session
    # (control/online_excitation.py): None where no online monitor ran (DARC)
    informed: bool | None = None
    uninformed_since_s: float | None = None   # seconds into the session; None while informed


@dataclass
class Record:
    axis: str                 # the drive's 0x1018 identity, or the name the user gave
    controller: str
    wall_s: float             # wall-clock epoch at the end of the session
    rate_hz: float
    trajectory: str           # trajectory.kind
    duration_s: float         # session time run
    ended: str                # completed | interrupted | fault: ...
    e_rms_m: float
    e_final_m: float          # e_F: max |z1| over the last cycle
    speed_rms_m_s: float      # commanded speed over the session
    speed_peak_m_s: float
    temperature_C: float | None = None
    axis_name: str = ""       # the user's name for the axis (health.axis), when given
    revision: str = ""        # the drive's 0x1018 revision, over a bus
    source: str = "run"       # run | life
    session: int = 0          # its number in the history (set by the store)
    estimates: list[Estimate] = field(default_factory=list)


def identity_of(report: dict) -> tuple[str, str] | None:
    """(axis key, revision) from the 0x1018 identity the master read over the bus: vendor,
    product and serial name one drive (a firmware update keeps the axis, the revision is
    kept beside it); None without one (an in-process run, a drive without 0x1018)."""
    ident = (((report or {}).get("drive") or {}).get("drive") or {}).get("identity") or {}
    if "serial number" not in ident and "product code" not in ident:
        return None
    parts = [ident.get(k, "0x????????") for k in ("vendor id", "product code", "serial number")]
    return "cia402:" + "-".join(p[2:] if p.startswith("0x") else p for p in parts), ident.get("revision number", "")


def commanded_speed(trajectory, n: int, ts: float) -> tuple[float, float]:
    """rms and peak |v_d| over the session's n samples (at most SPEED_SAMPLES of them)."""
    if n <= 0:
        return math.nan, math.nan
    step = max(1, n // SPEED_SAMPLES)
    v = np.array([trajectory.at(k * ts)[1] for k in range(0, n, step)])
    return float(np.sqrt(np.mean(v * v))), float(np.max(np.abs(v)))


def from_run(session, result, axis: str, *, axis_name: str = "", revision: str = "",
             temperature_C: float | None = None, wall_s: float) -> Record | None:
    """The record of one finished (or faulted, or interrupted) scalar run; None for a run
    without estimates (PID) or without a report."""
    report, rec, trajectory = result.report, result.recorder, result.trajectory
    if not report or not report.get("metrics") or not report.get("parameters"):
        return None
    params = report["parameters"]
    names = list(params["names"])
    n, ts = rec.count, session.period_s
    kind = report["controller"]
    shares = cf.trajectory_shares(session, trajectory, n)
    flags = cf.identified_flags(names, shares)
    se = _standard_errors(session, kind, rec, n, ts, len(names))
    informed, since = online_informed(report, names)
    vrms, vpeak = commanded_speed(trajectory, n, ts)
    m = report["metrics"]
    return Record(axis=axis, controller=kind, wall_s=wall_s, rate_hz=session.rate_hz,
                  trajectory=session.trajectory.kind, duration_s=n * ts, ended=report.get("ended", "completed"),
                  e_rms_m=m["e_rms_m"], e_final_m=m["e_final_max_m"], speed_rms_m_s=vrms, speed_peak_m_s=vpeak,
                  temperature_C=temperature_C, axis_name=axis_name, revision=revision, source="run",
                  estimates=[Estimate(nm, float(v), s, f, sh, float(t), inf, sn)
                             for nm, v, s, f, sh, t, inf, sn in zip(names, params["final"], se, flags,
                                                                    cf.share_of(names, shares), params["true"],
                                                                    informed, since)])


def online_informed(report: dict, names) -> tuple[list, list]:
    """Per parameter, whether the estimator's own window still informed it at the end of the
    run, and since when (s into the session) it did not: the report's ``excitation.online``
    (its ``uninformed`` list against kappa_p, its ``uninformed_since_s``). (None, None) for
    every parameter of a run without an online monitor (DARC: a fixed-gain estimator)."""
    online = ((report or {}).get("excitation") or {}).get("online")
    if not online:
        return [None] * len(names), [None] * len(names)
    uninformed = set(online.get("uninformed") or ())
    since = online.get("uninformed_since_s") or {}
    informed = [n not in uninformed for n in names]
    return informed, [None if ok or since.get(n) is None else float(since[n]) for n, ok in zip(names, informed)]


def has_covariance(session, kind: str, n: int) -> bool:
    """Whether a run of n samples has a standard error: the least squares estimator of DIARC
    or IARC keeps a covariance; DARC and the gradient estimator a fixed gain."""
    return kind in ("diarc", "iarc") and session.controller.estimator.kind == "least_squares" and n >= 4


def settled_standard_errors(gamma, chunks, n: int, ts: float, p: int) -> list[float]:
    """The standard errors from Gamma and the prediction error (39) of the run's second half
    where the estimator adapted; ``chunks``: (first sample, eps, adapting) in run order,
    the whole run (a recording's chunks, or one array each from the derived batch loop)."""
    moments, start_settled = cf.EpsMoments(), n // 2
    for start, eps, adapting in chunks:
        e, a = np.asarray(eps), np.asarray(adapting) > 0.5
        a[: max(0, min(len(a), start_settled - start))] = False     # the second half only
        moments.add(e[a])
    return cf.standard_errors(gamma, moments.long_run_variance(), ts, p)


def _standard_errors(session, kind: str, rec, n: int, ts: float, p: int) -> list[float]:
    if not has_covariance(session, kind, n):
        return [math.nan] * p
    cycles, gammas = rec.covariance(max(0, n - 64), n)
    if not len(cycles):
        return [math.nan] * p
    chunks = ((start, cols["eps_N"], cols["adapting"]) for start, cols in rec.chunks(("eps_N", "adapting")))
    return settled_standard_errors(gammas[-1], chunks, n, ts, p)
