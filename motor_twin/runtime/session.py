"""One drive session: controller, drive and recorder in a fixed-rate loop, and its report.

Per cycle k (the flow of DESIGN.md): the drive samples at SYNC k and reports position
and applied force, the controller computes the force, the drive applies it from SYNC k+1
on. The cycle is ``motor_twin.runtime.cycle``'s, which a session with several axes runs
too (``motor_twin.runtime.axes``): one axis is its list of one.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.base import Drive
from motor_twin.config import axis_names
from motor_twin.control.online_excitation import VERDICT_KEYS
from motor_twin.control.registry import build_controller
from motor_twin.control.trajectory import default_trajectory, session_cycles
from motor_twin.runtime.clock import LockstepClock
from motor_twin.runtime.cycle import LoopAxis, run_cycles
from motor_twin.runtime.drives import open_drive
from motor_twin.telemetry.report import run_report
from motor_twin.telemetry.recorder import Recorder


@dataclass
class RunResult:
    report: dict
    recorder: Recorder
    trajectory: object


def run_session(session, kind: str | None = None, drive: Drive | None = None, probe=None,
                label: str | None = None, observers=(), clock=None) -> RunResult:
    """Run one session. Without ``drive``, the twin plant is driven in-process (DirectDrive).

    ``probe`` is what only a simulation knows (``motor_twin.runtime.drives``): its
    ``true_parameters()`` now, kept by the recorder beside the estimates, and, if it has
    one, its own ``stats()`` (the twin's account of the run, in the report beside the
    master's). Without it the truth is unknown (NaN): a real drive.

    ``observers`` are background readers of the recorder (e.g. a Rerun streamer): each
    has ``start(recorder, info)`` called before the first cycle and ``stop()`` after the
    last, and runs in its own thread; the loop never calls them. An observer may also have
    ``finish(report)``: called with the finished report just before ``stop()`` when the
    run completed (so a recording can carry what is not in the signals, e.g. wall time).
    A drive with ``attach_recorder(recorder)`` gets the recorder before the loop, to add
    its own channels (bus load, lateness) and events (state changes, faults, EMCY).

    ``clock`` paces the loop (``motor_twin.runtime.clock``; default lockstep: no waiting).
    A realtime clock may skip cycles it missed: the recorder then holds fewer rows.

    The cycle is ``motor_twin.runtime.cycle.run_cycles``'s, over the list of this one axis
    (the loop of a session with several axes too).
    """
    trajectory = default_trajectory(session)
    ctrl = build_controller(session, trajectory, kind)
    if drive is None:
        setup = open_drive(session, None, in_process=True)
        drive, probe = setup.drive, setup.probe
    pace = clock or LockstepClock()
    axis = LoopAxis(axis_names(session)[0], session, ctrl, trajectory, drive, probe, tuple(observers),
                    label or ctrl.kind)

    def conclude(run, ended: str):
        rec = run.recorders[0]
        out = build_report(session, ctrl, rec, trajectory, run.wall_s, drive, probe)
        out["ended"] = ended
        if pace.stats():
            out["clock"] = pace.stats()
        return RunResult(out, rec, trajectory), [out]

    return run_cycles([axis], session_cycles(session, trajectory), session.period_s, conclude, clock=pace,
                      progress_label=label or ctrl.kind)


def build_report(session, ctrl, rec: Recorder, trajectory, wall_s: float, drive: Drive | None = None,
                 probe=None) -> dict:
    """The run's report from its recorder (``telemetry.report.run_report``, which ``inspect``
    calls on a recording read back); over a bus to the twin, with the twin's own account of
    the run (its probe's ``stats()``) beside the master's."""
    out = run_report(session, trajectory, rec, controller=ctrl.kind, parameter_names=ctrl.parameter_names,
                      command=ctrl.command_interface,
                      last_cycle_start_s=trajectory.last_cycle_start(rec.count / session.rate_hz),
                      wall_s=wall_s, drive_stats=drive.stats() if drive is not None else None,
                      online=_online_excitation(session, ctrl, rec))
    if out.get("drive") and probe is not drive and hasattr(probe, "stats"):
        out["drive"]["twin"] = probe.stats()
    return out


def _online_excitation(session, ctrl, rec: Recorder) -> dict | None:
    """Which estimates the estimator's own recent window (47) still informed at the end, and
    since when the others were not; for the general design also the verdict over every
    parameter it estimates, from its used samples (no replay of its rows exists)."""
    online = getattr(getattr(ctrl, "estimator", None), "online", None)
    if online is None or rec.count == 0:
        return None
    rep = online.report(ctrl.parameter_names)
    if online.grid is not None:
        sliding = online.sliding(session, ctrl.parameter_names).report()
        rep["verdict_over_all_parameters"] = {k: sliding[k] for k in VERDICT_KEYS if k in sliding} | {
            "parameters": list(ctrl.parameter_names)}
    return rep
