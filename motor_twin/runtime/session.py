"""One drive session: controller, drive and recorder in a fixed-rate loop.

Per cycle k (the flow of DESIGN.md): the drive samples at SYNC k and reports position
and applied force, the controller computes the force, the drive applies it from SYNC k+1
on. The loop stores into preallocated buffers and calls nothing else.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

from drivers.base import Drive, DriveFault
from motor_twin.control.online_excitation import VERDICT_KEYS
from motor_twin.control.registry import build_controller
from motor_twin.control.trajectory import default_trajectory, session_cycles
from motor_twin.runtime import interrupts
from motor_twin.runtime.clock import LockstepClock
from motor_twin.runtime.drives import open_drive
from motor_twin.runtime.progress import Progress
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
    """
    trajectory = default_trajectory(session)
    ctrl = build_controller(session, trajectory, kind)
    ts = session.period_s
    n = session_cycles(session, trajectory)
    if drive is None:
        setup = open_drive(session, None, in_process=True)
        drive, probe = setup.drive, setup.probe
    if ctrl.command_interface != drive.command_interface:
        raise DriveFault(f"the {ctrl.kind} controller computes {ctrl.command_interface}, but the {drive.name} "
                         f"drive takes {drive.command_interface}")
    rec = Recorder(n, ctrl.parameter_names, covariance=_covariance_of(ctrl))
    if probe is not None:
        truth = probe.true_parameters
    else:                                    # nobody knows the truth: NaN beside the estimates
        nan_truth = [float("nan")] * len(ctrl.parameter_names)

        def truth():
            return nan_truth

    info = {"controller": ctrl.kind, "session": session, "trajectory": trajectory,
            "label": label or ctrl.kind}
    if hasattr(drive, "attach_recorder"):
        drive.attach_recorder(rec)
    started = []
    report = None
    froze = False
    ns = time.perf_counter_ns
    pace = clock or LockstepClock()
    if hasattr(pace, "attach_recorder"):     # lateness and missed cycles as live channels
        pace.attach_recorder(rec)
    wall0 = time.perf_counter()

    def finished(ended: str) -> dict:
        # wall time of the loop only: telemetry shutdown (file flush, viewer) is not counted
        out = build_report(session, ctrl, rec, trajectory, time.perf_counter() - wall0, drive)
        out["ended"] = ended
        if out.get("drive") and probe is not drive and hasattr(probe, "stats"):   # the twin's own account
            out["drive"]["twin"] = probe.stats()
        if pace.stats():
            out["clock"] = pace.stats()
        return out

    try:
        try:
            with drive:                  # configured and enabled here; left safe whatever happens
                for obs in observers:
                    obs.start(rec, info)
                    started.append(obs)
                # Everything built so far lives for the whole run: frozen, the cyclic collector no
                # longer walks it (tens of thousands of objects: a full pass here took ~28 ms, 56
                # cycles at 2 kHz, in the middle of a realtime run). A caller that froze its own
                # objects (or an outer session) keeps its freeze; only ours is undone at the end.
                if gc.get_freeze_count() == 0:
                    gc.freeze()
                    froze = True
                with Progress(label or ctrl.kind, rec, n):
                    pace.start(ts, n)
                    wait, track, store = pace.wait, ctrl.track, rec.store
                    deferred = interrupts.PENDING      # Ctrl-C / SIGTERM a bus call held back
                    k = i = 0
                    while True:
                        if deferred[0]:
                            interrupts.check()
                        k = wait(k)
                        if k >= n:
                            break
                        t = k * ts
                        x, f_applied = drive.read(t)
                        c0 = ns()
                        u = ctrl.step(t, x, f_applied)
                        c1 = ns()
                        drive.write(u, track.xd)
                        store(i, t, ctrl, f_applied, (c1 - c0) * 1e-3, truth())
                        i += 1
                        k += 1
        except (DriveFault, KeyboardInterrupt) as exc:
            # The drive is safe already (``with drive`` quick-stopped it). The run up to here
            # is a result all the same: the caller still writes its report, frames, recording.
            ended = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"fault: {exc}"
            try:
                report = finished(ended)
            except Exception:          # noqa: BLE001 - a report that cannot be built must not hide the fault
                report = None
            exc.result = RunResult(report, rec, trajectory) if report is not None else None
            raise
        report = finished("completed")
    finally:
        if froze:
            gc.unfreeze()
        try:
            for obs in reversed(started):
                try:
                    if report is not None and hasattr(obs, "finish"):
                        obs.finish(report)
                finally:
                    obs.stop()
        finally:
            rec.close()              # the store's writer ends; what it wrote stays readable
    return RunResult(report, rec, trajectory)


def _covariance_of(ctrl):
    """The adaptation gain matrix Gamma the controller updates in place (LS), or holds (DARC,
    gradient); None for PID."""
    gamma = getattr(getattr(ctrl, "estimator", None), "gamma", None) or getattr(ctrl, "gamma", None)
    ok = isinstance(gamma, list) and gamma and all(isinstance(row, list) for row in gamma)
    return gamma if ok else None


def build_report(session, ctrl, rec: Recorder, trajectory, wall_s: float, drive: Drive | None = None) -> dict:
    """The run's report from its recorder (``telemetry.report.run_report``, which ``inspect``
    calls on a recording read back)."""
    return run_report(session, trajectory, rec, controller=ctrl.kind, parameter_names=ctrl.parameter_names,
                      command=ctrl.command_interface,
                      last_cycle_start_s=trajectory.last_cycle_start(rec.count / session.rate_hz),
                      wall_s=wall_s, drive_stats=drive.stats() if drive is not None else None,
                      online=_online_excitation(session, ctrl, rec))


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
