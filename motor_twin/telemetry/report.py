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
