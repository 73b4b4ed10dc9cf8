"""A session with several axes in one loop: one clock, every axis in lockstep.

Per cycle k, in axis order: ``read(t)`` on every drive (on a CiA 402 bus the first read of
a cycle sends the SYNC), then every controller's command plus the gantry's synchronising
term, then ``write()`` on every drive. The loop only sees a list of ``Drive`` objects: the
in-process plants (``DirectDrive``) or nodes on a bus. What couples the plants (the gantry's
beam) is a hook called once a cycle before the plants step: in-process that is here, on a
bus the twin that steps the plants calls it.

Each axis has its own recorder and its own report (``run_report``, as a one-axis run); the
session's report adds the contour error of an XY path and the skew of a gantry.
"""

from __future__ import annotations

import gc
import time
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from drivers.base import Drive, DriveFault
from motor_twin.config import axis_names, axis_sessions
from motor_twin.control.gantry_sync import GantrySync
from motor_twin.control.path import XYPathCurve
from motor_twin.control.registry import build_controller
from motor_twin.control.trajectory import default_trajectory, session_cycles
from motor_twin.plant.coupling import BeamCoupling
from motor_twin.runtime import interrupts
from motor_twin.runtime.clock import LockstepClock
from motor_twin.runtime.drives import open_drive
from motor_twin.runtime.session import RunResult, _covariance_of, build_report
from motor_twin.telemetry import schema
from motor_twin.telemetry.recorder import Recorder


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
    for name, ctrl, drive in zip(names, ctrls, drives):
        if ctrl.command_interface != drive.command_interface:
            raise DriveFault(f"axis {name}: the {ctrl.kind} controller computes {ctrl.command_interface}, but the "
                             f"{drive.name} drive takes {drive.command_interface}")
    sync = None
    if session.gantry is not None:
        sync = GantrySync(session.gantry, index[session.gantry.axes[0]], index[session.gantry.axes[1]], ts)
    recs = [Recorder(n, c.parameter_names, covariance=_covariance_of(c)) for c in ctrls]
    together = _Together(session, index, recs)
    truths = [_truth_of(p, c) for p, c in zip(probes, ctrls)]
    measured = np.zeros((n, len(drives)))        # each drive's own position: the contour and skew read it
    times = np.zeros(n)
    live = [True] * len(drives)
    stopped: dict[str, str] = {}
    ended = "completed"
    pace = clock or LockstepClock()
    if hasattr(pace, "attach_recorder"):     # lateness and missed cycles, beside the first axis's signals
        pace.attach_recorder(recs[0])
    wall0 = time.perf_counter()
    ns = time.perf_counter_ns
    m = len(drives)
    xs, fs, us = [0.0] * m, [0.0] * m, [0.0] * m
    i = 0
    observers = observers or [()] * m
    started: list[tuple[int, object]] = []
    result = None
    try:
        with ExitStack() as stack:
            for drive in drives:
                stack.enter_context(drive)       # each left safe on the way out, whatever happens
            for j, axis_observers in enumerate(observers):
                info = {"controller": ctrls[j].kind, "session": sessions[j], "trajectory": trajectories[j],
                        "label": names[j]}
                for obs in axis_observers:
                    obs.start(recs[j], info)
                    started.append((j, obs))
            for rec, drive in zip(recs, drives):
                if hasattr(drive, "attach_recorder"):
                    drive.attach_recorder(rec)
            # as in the one-axis loop (runtime/session.py): what lives for the whole run is frozen,
            # so a full pass of the cyclic collector does not land inside a realtime cycle
            if gc.get_freeze_count() == 0:
                gc.freeze()
                stack.callback(gc.unfreeze)
            pace.start(ts, n)
            deferred = interrupts.PENDING
            k = 0
            while True:
                if deferred[0]:
                    interrupts.check()
                k = pace.wait(k)
                if k >= n:
                    break
                t = k * ts
                if before_cycle is not None:
                    before_cycle()
                for j in range(m):
                    if live[j]:
                        try:
                            xs[j], fs[j] = drives[j].read(t)
                        except DriveFault as exc:
                            if session.axes_stop == "all":
                                raise DriveFault(f"axis {names[j]}: {exc}") from exc
                            live[j] = False                 # axes_stop own: this axis alone stops
                            drives[j].disable()
                            stopped[names[j]] = str(exc)
                given = sync.measurements(xs) if sync is not None else xs
                c0 = ns()
                for j in range(m):
                    us[j] = ctrls[j].step(t, given[j], fs[j]) if live[j] else 0.0
                if sync is not None:
                    sync.add_terms(us, xs)
                compute_us = (ns() - c0) * 1e-3 / m
                for j in range(m):
                    if live[j]:
                        drives[j].write(us[j], ctrls[j].track.xd)
                together.store(i, t, xs)
                for j in range(m):
                    recs[j].store(i, t, ctrls[j], fs[j], compute_us, truths[j]())
                    measured[i, j] = xs[j]
                times[i] = t
                i += 1
                k += 1
    except (DriveFault, KeyboardInterrupt) as exc:
        ended = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"fault: {exc}"
        report = _session_report(session, sessions, names, ctrls, recs, trajectories, drives, probes,
                                 times[:i], measured[:i], time.perf_counter() - wall0, ended, stopped, pace.stats(),
                                 together.contour_errors(i))
        result = exc.result = AxesResult(report, _results(report, recs, trajectories, names), names,
                                         times[:i], measured[:i], together.contour_errors(i))
        raise
    else:
        report = _session_report(session, sessions, names, ctrls, recs, trajectories, drives, probes,
                                 times[:i], measured[:i], time.perf_counter() - wall0, ended, stopped, pace.stats(),
                                 together.contour_errors(i))
        result = AxesResult(report, _results(report, recs, trajectories, names), names, times[:i], measured[:i],
                            together.contour_errors(i))
    finally:
        try:
            for j, obs in reversed(started):
                try:
                    if result is not None and hasattr(obs, "finish"):
                        obs.finish(result.report["axes"][names[j]])
                finally:
                    obs.stop()
        finally:
            for rec in recs:
                rec.close()
    return result


def _truth_of(probe, ctrl):
    if probe is not None:
        return probe.true_parameters
    nan_truth = [float("nan")] * len(ctrl.parameter_names)
    return lambda: nan_truth


def _results(report, recs, trajectories, names) -> list[RunResult]:
    return [RunResult(report["axes"][name], rec, tr) for name, rec, tr in zip(names, recs, trajectories)]


def _session_report(session, sessions, names, ctrls, recs, trajectories, drives, probes, t, measured,
                    wall_s, ended, stopped, clock_stats=None, contour_errors=None) -> dict:
    axes = {}
    for name, s, ctrl, rec, tr, drive, probe in zip(names, sessions, ctrls, recs, trajectories, drives, probes):
        rep = build_report(s, ctrl, rec, tr, wall_s, drive)
        if rep.get("drive") and probe is not drive and hasattr(probe, "stats"):
            rep["drive"]["twin"] = probe.stats()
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
