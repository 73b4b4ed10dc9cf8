"""A session with several axes in one loop: one clock, every axis in lockstep.

Per cycle k, in axis order: ``read(t)`` on every drive (on a CiA 402 bus the first read of
a cycle sends the SYNC), then every controller's command plus the gantry's synchronising
term, then ``write()`` on every drive: the cycle of ``motor_twin.runtime.cycle``, which a
one-axis session runs as its list of one. The loop only sees a list of ``Drive`` objects: the
in-process plants (``DirectDrive``) or nodes on a bus. What couples the plants (the gantry's
beam) is a hook called once a cycle before the plants step: in-process that is here, on a
bus the twin that steps the plants calls it.

Each axis has its own recorder and its own report (``run_report``, as a one-axis run); the
session's report adds the contour error of an XY path and the skew of a gantry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.base import Drive
from motor_twin.config import axis_names, axis_sessions
from motor_twin.control.gantry_sync import GantrySync
from motor_twin.control.path import XYPathCurve
from motor_twin.control.registry import build_controller
from motor_twin.control.trajectory import default_trajectory, session_cycles
from motor_twin.plant.coupling import BeamCoupling
from motor_twin.runtime.clock import LockstepClock
from motor_twin.runtime.cycle import LoopAxis, run_cycles
from motor_twin.runtime.drives import open_drive
from motor_twin.runtime.session import RunResult, build_report
from motor_twin.telemetry import schema


@dataclass
class AxesResult:
    report: dict                  # {"axes": {name: report}, "contour": ..., "gantry": ..., "ended": ...}
    results: list[RunResult]      # one per axis, in axis order
    names: list[str]
    times_s: np.ndarray | None = None     # t of each cycle run
    measured_m: np.ndarray | None = None  # (cycles, axes): each drive's own position (contour, skew)
    contour_error_m: np.ndarray | None = None   # per cycle, of an XY path: the distance to the path


def run_axes(session, kind: str | None = None, drives: list[Drive] | None = None, probes=None,
             before_cycle=None, clock=None, observers=None) -> AxesResult:
    """Run every axis of ``session`` in lockstep. Without ``drives``, each axis's twin plant
    is driven in-process and the gantry's beam (if any) couples the plants here; with
    ``drives`` (one per axis, in axis order), ``before_cycle`` is whatever must run before
    the plants step (None where the drive side does it).

    ``observers``: one list per axis, in axis order, of background readers of that axis's
    recorder, with the protocol of ``run_session``'s (``start(recorder, info)`` before the
    first cycle, ``finish(report)`` with the axis's report, ``stop()`` after the last)."""
    sessions = axis_sessions(session)
    names = axis_names(session)
    trajectories = [default_trajectory(s) for s in sessions]
    ctrls = [build_controller(s, tr, kind) for s, tr in zip(sessions, trajectories)]
    ts = session.period_s
    n = max(session_cycles(s, tr) for s, tr in zip(sessions, trajectories))
    index = {name: j for j, name in enumerate(names)}
    if drives is None:
        setups = [open_drive(s, None, in_process=True) for s in sessions]
        drives, probes = [su.drive for su in setups], [su.probe for su in setups]
        if session.gantry is not None:
            beam = BeamCoupling(session.gantry, index[session.gantry.axes[0]], index[session.gantry.axes[1]])
            plants = [d.plant for d in drives]

            def before_cycle():
                beam.before_step(plants)
    probes = probes or [None] * len(drives)
    sync = None
    if session.gantry is not None:
        sync = GantrySync(session.gantry, index[session.gantry.axes[0]], index[session.gantry.axes[1]], ts)
    observers = observers or [()] * len(drives)
    axes = [LoopAxis(name, s, ctrl, tr, drive, probe, tuple(obs), name)
            for name, s, ctrl, tr, drive, probe, obs in zip(names, sessions, ctrls, trajectories, drives, probes,
                                                            observers)]
    pace = clock or LockstepClock()
    together: list[_Together] = []

    def together_on(recs):
        together.append(_Together(session, index, recs))
        return together[0].store

    def conclude(run, ended: str):
        t, measured = run.times_s, run.measured_m
        errors = together[0].contour_errors(run.cycles)
        report = _session_report(session, sessions, names, ctrls, run.recorders, trajectories, drives, probes,
                                 t, measured, run.wall_s, ended, run.stopped, pace.stats(), errors)
        result = AxesResult(report, _results(report, run.recorders, trajectories, names), names, t, measured,
                            errors)
        return result, [report["axes"][name] for name in names]

    return run_cycles(axes, n, ts, conclude, clock=pace, before_cycle=before_cycle, sync=sync,
                      axes_stop=session.axes_stop, keep_positions=True, progress_label=" + ".join(names),
                      after_write=together_on)


def _results(report, recs, trajectories, names) -> list[RunResult]:
    return [RunResult(report["axes"][name], rec, tr) for name, rec, tr in zip(names, recs, trajectories)]


def _session_report(session, sessions, names, ctrls, recs, trajectories, drives, probes, t, measured,
                    wall_s, ended, stopped, clock_stats=None, contour_errors=None) -> dict:
    axes = {}
    for name, s, ctrl, rec, tr, drive, probe in zip(names, sessions, ctrls, recs, trajectories, drives, probes):
        rep = build_report(s, ctrl, rec, tr, wall_s, drive, probe)
        rep["axis"] = name
        rep["node_id"] = s.drive.node_id
        rep["ended"] = f"stopped: {stopped[name]}" if name in stopped else ended
        axes[name] = rep
    out = {"axes": axes, "rate_hz": session.rate_hz, "duration_s": len(t) / session.rate_hz,
           "axes_stop": session.axes_stop, "ended": ended}
    if clock_stats:
        out["clock"] = clock_stats
    index = {name: j for j, name in enumerate(names)}
    if session.path is not None and len(t):
        jx, jy = index[session.path.axes[0]], index[session.path.axes[1]]
        out["contour"] = contour_summary(session.path, contour_errors)
    if session.gantry is not None and len(t):
        j1, j2 = index[session.gantry.axes[0]], index[session.gantry.axes[1]]
        out["gantry"] = skew_report(session.gantry, measured[:, j1] - measured[:, j2])
    return out


class _Together:
    """What the axes do together, computed each cycle from the positions the loop has just
    read (the measured ones, not what a mean/difference sync gives the controllers): the XY
    point and its contour error on the path's first axis's recorder, the gantry's skew on
    its first axis's, as recorder channels (schema.XY_*_CHANNEL, GANTRY_SKEW_CHANNEL) that
    a background streamer sends while the run goes; the contour errors also kept whole for
    the report."""

    def __init__(self, session, index: dict[str, int], recs):
        self.path = self.gantry = None
        if session.path is not None:
            self.jx, self.jy = index[session.path.axes[0]], index[session.path.axes[1]]
            self.curve = XYPathCurve(session.path)
            rec = self.path_rec = recs[self.jx]
            self.bx, self.by, self.be = (rec.add_channel(schema.XY_X_CHANNEL), rec.add_channel(schema.XY_Y_CHANNEL),
                                         rec.add_channel(schema.XY_CONTOUR_CHANNEL))
            self.errors = np.zeros(recs[0].cycles)
            self.path = session.path
        if session.gantry is not None:
            self.j1, self.j2 = index[session.gantry.axes[0]], index[session.gantry.axes[1]]
            self.skew_rec = recs[self.j1]
            self.bs = self.skew_rec.add_channel(schema.GANTRY_SKEW_CHANNEL)
            self.gantry = session.gantry

    def store(self, i: int, t: float, xs) -> None:
        """Cycle i's figures, before the recorders store the cycle (their slot is row i)."""
        if self.path is not None:
            x, y = xs[self.jx], xs[self.jy]
            e = self.curve.contour_error_at(t, x, y)
            j = self.path_rec.slot
            self.bx[j], self.by[j], self.be[j] = x, y, e
            self.errors[i] = e
        if self.gantry is not None:
            self.bs[self.skew_rec.slot] = xs[self.j1] - xs[self.j2]

    def contour_errors(self, count: int):
        """The contour error of the first ``count`` cycles (None without a path, or none run)."""
        if self.path is None or not count:
            return None
        return self.errors[:count]


def contour_summary(path_cfg, err) -> dict:
    """The report's contour entry from the per-cycle contour errors."""
    return {"axes": list(path_cfg.axes), "kind": path_cfg.kind,
            "method": "radial (exact)" if path_cfg.kind == "circle" else "nearest point of the sampled path",
            "rms_m": float(np.sqrt(np.mean(err * err))), "max_m": float(err.max())}


def skew_report(gantry, skew) -> dict:
    """The gantry's skew y1 - y2 (measured positions), rms and largest magnitude."""
    return {"axes": list(gantry.axes), "sync": gantry.sync, "rms_m": float(np.sqrt(np.mean(skew * skew))),
            "max_m": float(np.abs(skew).max())}
