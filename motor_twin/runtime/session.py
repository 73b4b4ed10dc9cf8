"""One drive session: controller, drive and recorder in a fixed-rate loop.

Per cycle k (the flow of DESIGN.md): the drive samples at SYNC k and reports position
and applied force, the controller computes the force, the drive applies it from SYNC k+1
on. The loop stores into preallocated buffers and calls nothing else.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from drivers.base import Drive
from drivers.direct import DirectDrive
from motor_twin.control.registry import build_controller
from motor_twin.control.robust import theorem1_report
from motor_twin.control.trajectory import build_trajectory
from motor_twin.plant.motor import LinearMotor
from motor_twin.runtime.progress import Progress
from motor_twin.telemetry.metrics import parameter_errors, percentile_us, tracking_metrics
from motor_twin.telemetry.recorder import Recorder


@dataclass
class RunResult:
    report: dict
    recorder: Recorder
    trajectory: object


def session_cycles(session, trajectory) -> int:
    duration = session.duration_s if session.duration_s is not None else trajectory.duration_s
    return max(1, int(round(duration * session.rate_hz)))


def default_trajectory(session):
    duration = session.duration_s if session.duration_s is not None else 10.0
    return build_trajectory(session.trajectory, duration)


def run_session(session, kind: str | None = None, drive: Drive | None = None,
                plant: LinearMotor | None = None, label: str | None = None,
                observers=()) -> RunResult:
    """Run one session. Without ``drive``, the twin plant is driven in-process (DirectDrive).

    ``observers`` are background readers of the recorder (e.g. a Rerun streamer): each
    has ``start(recorder, info)`` called before the first cycle and ``stop()`` after the
    last, and runs in its own thread; the loop never calls them.
    """
    trajectory = default_trajectory(session)
    ctrl = build_controller(session, trajectory, kind)
    ts = session.period_s
    n = session_cycles(session, trajectory)
    if drive is None:
        plant = plant or LinearMotor(session.motor, session.encoder, ts, session.seed)
        drive = DirectDrive(plant, ts)
    rec = Recorder(n, ctrl.parameter_names)
    nan_truth = [float("nan")] * len(ctrl.parameter_names)

    info = {"controller": ctrl.kind, "session": session, "trajectory": trajectory,
            "label": label or ctrl.kind}
    drive.configure()
    drive.enable()
    started = []
    clock = time.perf_counter_ns
    wall0 = time.perf_counter()
    try:
        for obs in observers:
            obs.start(rec, info)
            started.append(obs)
        with Progress(label or ctrl.kind, rec, n):
            for k in range(n):
                t = k * ts
                x, f_applied = drive.read(t)
                c0 = clock()
                u = ctrl.step(t, x, f_applied)
                c1 = clock()
                drive.write(u)
                rec.store(k, t, ctrl, f_applied, (c1 - c0) * 1e-3,
                          plant.true_parameters if plant is not None else nan_truth)
    finally:
        drive.disable()
        for obs in reversed(started):
            obs.stop()
    wall = time.perf_counter() - wall0
    report = build_report(session, ctrl, rec, trajectory, wall, drive)
    return RunResult(report, rec, trajectory)


def build_report(session, ctrl, rec: Recorder, trajectory, wall_s: float, drive: Drive | None = None) -> dict:
    t = rec.view("t_s")
    metrics = tracking_metrics(t, rec.view("z1_m"), rec.view("force_cmd_N"),
                               trajectory.last_cycle_start(rec.count / session.rate_hz))
    compute = rec.view("compute_us")
    report = {
        "controller": ctrl.kind,
        "rate_hz": session.rate_hz,
        "duration_s": rec.count / session.rate_hz,
        "metrics": metrics,
        "parameters": None,
        "loop": {"cycles": rec.count,
                 "compute_p50_us": percentile_us(compute, 50),
                 "compute_p99_us": percentile_us(compute, 99)},
        "wall_s": wall_s,
    }
    if ctrl.parameter_names and rec.count:
        lo, hi = session.controller.bounds.as_lists()
        report["parameters"] = parameter_errors(
            ctrl.parameter_names, rec.theta_true()[-1], rec.theta()[-1],
            [h - l for l, h in zip(lo, hi)])
    if ctrl.kind in ("diarc", "iarc", "darc"):
        report["robust"] = theorem1_report(session, trajectory, t, rec.view("z1_m"), rec.view("z2_m_s"),
                                           fast_term=ctrl.kind == "diarc")
    if drive is not None and drive.stats():
        report["drive"] = drive.stats()
    return report
