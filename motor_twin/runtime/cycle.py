"""The cycle every session runs, for a list of axes: a one-axis session is the list of one.

Per cycle k, in axis order: ``read(t)`` on every drive (on a CiA 402 bus the first read of a
cycle sends the SYNC; the drive samples at SYNC k and reports position and applied force),
then every controller's command (plus a gantry's synchronising term), then ``write()`` on
every drive (applied from SYNC k+1 on), then every axis's recorder stores its row. The loop
stores into preallocated buffers and calls nothing else: observers (Rerun, the progress
line) read the recorders from their own threads.

What the loop does once for every kind of session: the controller/drive command-interface
check, each drive left safe on the way out (``with drive``), the recorders given to the
drives and the clock, the collector frozen, interrupts and faults turned into a partial
result, and the observers started, finished and stopped. What differs between a one-axis
and a multi-axis session (the shape of the report) is the caller's ``conclude``.
"""

from __future__ import annotations

import gc
import time
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from drivers.base import Drive, DriveFault
from motor_twin.runtime import interrupts
from motor_twin.runtime.clock import LockstepClock
from motor_twin.runtime.progress import Progress
from motor_twin.telemetry.recorder import Recorder


@dataclass
class LoopAxis:
    """One axis as the loop drives it: its controller, its drive and, from a simulation, the
    probe that knows the truth (``motor_twin.runtime.drives``; None for a real drive)."""
    name: str
    session: object
    ctrl: object
    trajectory: object
    drive: Drive
    probe: object = None
    observers: tuple = ()         # background readers of this axis's recorder
    label: str = ""               # the observers' label of this axis


@dataclass
class LoopRun:
    """What the loop leaves for the caller's report: the cycles run so far."""
    axes: list[LoopAxis]
    recorders: list[Recorder]     # one per axis, in axis order
    cycles: int                   # rows stored (a realtime clock may have skipped cycles)
    stopped: dict[str, str]       # axes_stop own: each axis that stopped alone, and why
    wall_s: float                 # the loop's wall time (telemetry shutdown not counted)
    times_s: np.ndarray | None = None      # t of each cycle run (with ``keep_positions``)
    measured_m: np.ndarray | None = None   # (cycles, axes): each drive's own position


def run_cycles(axes: list[LoopAxis], cycles: int, period_s: float, conclude, clock=None, before_cycle=None,
               sync=None, axes_stop: str = "all", keep_positions: bool = False, progress_label: str = "",
               after_write=None):
    """Run ``cycles`` cycles of ``period_s`` over ``axes``; what ``conclude`` makes of them.

    ``conclude(run: LoopRun, ended)`` builds the caller's result and returns it with each
    axis's report (for the observers' ``finish``); ``ended`` is ``completed``,
    ``interrupted`` or ``fault: ...``. A fault or an interrupt is raised again with the
    partial result as its ``result`` (None if even that could not be built).

    ``clock`` paces the loop (``motor_twin.runtime.clock``; default lockstep: no waiting);
    its lateness channels go beside the first axis's signals. ``before_cycle()``: what must
    run before the plants step (an in-process gantry's beam). ``sync``: a gantry's
    synchronising term (``measurements(xs)`` the controllers see, ``add_terms(us, xs)``).
    ``axes_stop``: ``all`` (a fault on one axis stops every axis) or ``own`` (that axis alone
    is disabled, the others run on). ``keep_positions``: keep each cycle's t and each drive's
    position (a contour error or a skew reads them). ``after_write(recorders)``: called once
    with the axes' recorders (to add channels of its own) it returns ``hook(i, t, xs)``,
    called every cycle after the writes and before the recorders store row i, with the
    positions the drives reported (what the axes do together: the XY point, the skew)."""
    m = len(axes)
    named = m > 1                     # a one-axis session's messages stay as they always read
    for a in axes:
        if a.ctrl.command_interface != a.drive.command_interface:
            where = f"axis {a.name}: " if named else ""
            raise DriveFault(f"{where}the {a.ctrl.kind} controller computes {a.ctrl.command_interface}, but the "
                             f"{a.drive.name} drive takes {a.drive.command_interface}")
    recs = [Recorder(cycles, a.ctrl.parameter_names, covariance=covariance_of(a.ctrl)) for a in axes]
    truths = [_truth_of(a.probe, a.ctrl) for a in axes]
    together = after_write(recs) if after_write is not None else None
    for a, rec in zip(axes, recs):
        if hasattr(a.drive, "attach_recorder"):   # its own channels (bus load) and events (state, EMCY)
            a.drive.attach_recorder(rec)
        if hasattr(a.ctrl, "attach_recorder"):    # signals of its own (the derived design's z3)
            a.ctrl.attach_recorder(rec)
    pace = clock or LockstepClock()
    if hasattr(pace, "attach_recorder"):          # lateness and missed cycles as live channels
        pace.attach_recorder(recs[0])
    times = np.zeros(cycles) if keep_positions else None
    measured = np.zeros((cycles, m)) if keep_positions else None
    stopped: dict[str, str] = {}
    started: list[tuple[int, object]] = []
    result = axis_reports = None
    froze = False
    ns = time.perf_counter_ns
    wall0 = time.perf_counter()

    def so_far() -> LoopRun:
        i = recs[0].count
        return LoopRun(axes, recs, i, stopped, time.perf_counter() - wall0,
                       times[:i] if times is not None else None, measured[:i] if measured is not None else None)

    try:
        try:
            with ExitStack() as stack:
                for a in axes:
                    stack.enter_context(a.drive)   # configured and enabled; left safe whatever happens
                for j, (a, rec) in enumerate(zip(axes, recs)):
                    info = {"controller": a.ctrl.kind, "session": a.session, "trajectory": a.trajectory,
                            "label": a.label}
                    for obs in a.observers:
                        obs.start(rec, info)
                        started.append((j, obs))
                # Everything built so far lives for the whole run: frozen, the cyclic collector no
                # longer walks it (tens of thousands of objects: a full pass here took ~28 ms, 56
                # cycles at 2 kHz, in the middle of a realtime run). A caller that froze its own
                # objects (or an outer session) keeps its freeze; only ours is undone at the end.
                if gc.get_freeze_count() == 0:
                    gc.freeze()
                    froze = True
                with Progress(progress_label, recs[0], cycles):
                    pace.start(period_s, cycles)
                    wait = pace.wait
                    drives = [a.drive for a in axes]
                    reads = [a.drive.read for a in axes]
                    writes = [a.drive.write for a in axes]
                    ctrls = [a.ctrl for a in axes]
                    steps = [a.ctrl.step for a in axes]
                    tracks = [a.ctrl.track for a in axes]
                    stores = [rec.store for rec in recs]
                    js = range(m)
                    xs, fs, us, cs = [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m
                    live = [True] * m
                    deferred = interrupts.PENDING      # Ctrl-C / SIGTERM a bus call held back
                    k = i = 0
                    while True:
                        if deferred[0]:
                            interrupts.check()
                        k = wait(k)
                        if k >= cycles:
                            break
                        t = k * period_s
                        if before_cycle is not None:
                            before_cycle()
                        for j in js:
                            if live[j]:
                                try:
                                    xs[j], fs[j] = reads[j](t)
                                except DriveFault as exc:
                                    if axes_stop == "all":
                                        if named:
                                            raise DriveFault(f"axis {axes[j].name}: {exc}") from exc
                                        raise
                                    live[j] = False             # axes_stop own: this axis alone stops
                                    drives[j].disable()
                                    stopped[axes[j].name] = str(exc)
                                    us[j] = cs[j] = 0.0
                        given = sync.measurements(xs) if sync is not None else xs
                        for j in js:
                            if live[j]:
                                c0 = ns()
                                us[j] = steps[j](t, given[j], fs[j])
                                cs[j] = (ns() - c0) * 1e-3
                        if sync is not None:
                            sync.add_terms(us, xs)
                        for j in js:
                            if live[j]:
                                writes[j](us[j], tracks[j].xd)
                        if together is not None:
                            together(i, t, xs)
                        for j in js:
                            stores[j](i, t, ctrls[j], fs[j], cs[j], truths[j]())
                        if measured is not None:
                            measured[i] = xs
                            times[i] = t
                        i += 1
                        k += 1
        except (DriveFault, KeyboardInterrupt) as exc:
            # Every drive is safe already (its ``with`` quick-stopped it). The run up to here is a
            # result all the same: the caller still writes its report, frames, recording.
            ended = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"fault: {exc}"
            try:
                result, axis_reports = conclude(so_far(), ended)
            except Exception:          # noqa: BLE001 - a report that cannot be built must not hide the fault
                result = axis_reports = None
            exc.result = result
            raise
        result, axis_reports = conclude(so_far(), "completed")
    finally:
        if froze:
            gc.unfreeze()
        try:
            for j, obs in reversed(started):
                try:
                    if axis_reports is not None and hasattr(obs, "finish"):
                        obs.finish(axis_reports[j])
                finally:
                    obs.stop()
        finally:
            for rec in recs:
                rec.close()              # the store's writer ends; what it wrote stays readable
    return result


def covariance_of(ctrl):
    """The adaptation gain matrix Gamma the controller updates in place (LS), or holds (DARC,
    gradient); None for PID."""
    gamma = getattr(getattr(ctrl, "estimator", None), "gamma", None) or getattr(ctrl, "gamma", None)
    ok = isinstance(gamma, list) and gamma and all(isinstance(row, list) for row in gamma)
    return gamma if ok else None


def _truth_of(probe, ctrl):
    """What the recorder keeps beside the estimates: the probe's truth now, or NaN when nobody
    knows it (a real drive)."""
    if probe is not None:
        return probe.true_parameters
    nan_truth = [float("nan")] * len(ctrl.parameter_names)
    return lambda: nan_truth
