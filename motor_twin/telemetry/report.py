"""The run report (the JSON of ``motor-twin run --report``) from plain signal arrays.

One function for both producers: the session builds it from its recorder, ``motor-twin
inspect`` from a recording read back, so the two cannot drift apart.
"""

from __future__ import annotations

import numpy as np

from motor_twin.telemetry.metrics import parameter_errors, percentile_us, tracking_metrics


def assemble_report(*, controller: str, rate_hz: float, t_s: np.ndarray, z1_m: np.ndarray,
                    force_cmd_N: np.ndarray, compute_us: np.ndarray, last_cycle_start_s: float,
                    parameter_names, theta_final, truth_final, bounds_lo, bounds_hi,
                    wall_s: float, robust: dict | None = None, drive_stats: dict | None = None) -> dict:
    """``theta_final``/``truth_final``: estimate and true value at the last cycle (truth NaN
    when unknown, i.e. a real drive); bounds are the configured [lo, hi] per parameter;
    ``robust``: the Theorem 1 section (control.robust), None for PID."""
    cycles = len(t_s)
    report = {
        "controller": controller,
        "rate_hz": rate_hz,
        "duration_s": cycles / rate_hz,
        "metrics": tracking_metrics(t_s, z1_m, force_cmd_N, last_cycle_start_s),
        "parameters": None,
        "loop": {"cycles": cycles,
                 "compute_p50_us": percentile_us(compute_us, 50),
                 "compute_p99_us": percentile_us(compute_us, 99)},
        "wall_s": wall_s,
    }
    if parameter_names and cycles:
        report["parameters"] = parameter_errors(parameter_names, truth_final, theta_final,
                                                [h - l for l, h in zip(bounds_lo, bounds_hi)])
    if robust is not None:
        report["robust"] = robust
    if drive_stats:
        report["drive"] = drive_stats
    return report


def chunked_report(session, trajectory, rec, *, controller: str, parameter_names, command: str,
                   last_cycle_start_s: float, wall_s: float, drive_stats: dict | None = None) -> dict:
    """The report of a run too long for whole-run arrays, read chunk by chunk from ``rec``
    (a ``telemetry.recorder.ChunkReader``: the session's recorder, or a long recording read
    back by ``telemetry.recording``): the metrics exact, the compute-time percentiles binned,
    Theorem 1 and the excitation windows by the same reductions as a short run's (whose
    whole run is their one chunk), in two passes where a maximum comes first."""
    from motor_twin.control.excitation import excitation_chunked
    from motor_twin.control.robust import theorem1_report_chunked
    from motor_twin.telemetry.metrics import recorded_percentiles, recorded_tracking_metrics

    n = rec.count
    p50, p99 = recorded_percentiles(rec, "compute_us", (50, 99))
    report = {
        "controller": controller, "rate_hz": session.rate_hz, "duration_s": n / session.rate_hz,
        "metrics": recorded_tracking_metrics(rec, last_cycle_start_s),
        "parameters": None,
        "loop": {"cycles": n, "compute_p50_us": p50, "compute_p99_us": p99},
        "wall_s": wall_s, "command": command,
    }
    if parameter_names and n:
        lo, hi = session.controller.bounds.as_lists(parameter_names)
        report["parameters"] = parameter_errors(parameter_names, rec.theta_true(n - 1)[-1],
                                                rec.theta(n - 1)[-1], [h - l for l, h in zip(lo, hi)])
    if controller in ("diarc", "iarc", "darc"):
        report["robust"] = theorem1_report_chunked(session, trajectory,
                                                   lambda: rec.chunks(("t_s", "z1_m", "z2_m_s")),
                                                   fast_term=controller == "diarc")
    if drive_stats:
        report["drive"] = drive_stats
    if n > 2:
        # eq. (47), the regressor filters replayed chunk after chunk (their state carried)
        report["excitation"] = excitation_chunked(session, trajectory, n,
                                                  rec.chunks(("position_m", "force_applied_N")))
    return report
