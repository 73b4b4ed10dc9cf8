"""The run report (the JSON of ``motor-twin run --report``) from a run's recorded rows.

One function for both producers and for every length of run: the session builds it from
its recorder, ``motor-twin inspect`` from a recording read back, both through the
``telemetry.recorder.ChunkReader`` interface. The rows come as chunks (``chunks``): a run
within the whole-run limit is one chunk, so its figures are those of whole-run arrays; a
longer one (a day's soak) is reduced chunk by chunk by the same lines, in bounded memory.
"""

from __future__ import annotations

import numpy as np

from motor_twin.telemetry.metrics import parameter_errors, recorded_percentiles, recorded_tracking_metrics

ARC_KINDS = ("diarc", "iarc", "darc")      # the designs Theorem 1 and Theorem 2 speak of


def run_report(session, trajectory, rec, *, controller: str, parameter_names, command: str,
               last_cycle_start_s: float, wall_s: float, drive_stats: dict | None = None,
               online: dict | None = None) -> dict:
    """The report of one run read from ``rec`` (a ``ChunkReader``: the session's recorder, or
    a recording's reader). ``command``: what u_rms is in (force_N, voltage_V);
    ``drive_stats``: the drive's account of the bus, None in-process; ``online``: what the
    estimator's own recent window (47) said at the end (``control.online_excitation``), kept
    in the run's summary so a recording read back reports it too."""
    from motor_twin.control.excitation import excitation_chunked
    from motor_twin.control.robust import Z3_CHANNEL, theorem1_report_chunked

    n = rec.count
    p50, p99 = recorded_percentiles(rec, "compute_us", (50, 99))
    report = {
        "controller": controller,
        "rate_hz": session.rate_hz,
        "duration_s": n / session.rate_hz,
        "metrics": recorded_tracking_metrics(rec, last_cycle_start_s),
        "parameters": None,
        "loop": {"cycles": n, "compute_p50_us": p50, "compute_p99_us": p99},
        "wall_s": wall_s,
    }
    has_params = bool(parameter_names) and n > 0
    if has_params:
        lo, hi = session.controller.bounds.as_lists(tuple(parameter_names))
        report["parameters"] = parameter_errors(parameter_names, rec.theta_true(n - 1)[-1], rec.theta(n - 1)[-1],
                                                [h - l for l, h in zip(lo, hi)])
    if controller in ARC_KINDS:
        # the bound next to what was measured, in two passes where a maximum comes first
        # z3 where the controller recorded it (the derived design at n = 3)
        errors = ("t_s", "z1_m", "z2_m_s") + ((Z3_CHANNEL,) if Z3_CHANNEL in rec.channels else ())
        report["robust"] = theorem1_report_chunked(session, trajectory, lambda: rec.chunks(errors),
                                                   fast_term=controller == "diarc")
    if drive_stats:
        report["drive"] = drive_stats
    report["command"] = command
    if n > 2:
        # persistent excitation of the estimator's filtered regressor, eq. (47), replayed from
        # the recorded position and applied force (the loop computes none of it), the filters'
        # state carried from chunk to chunk
        report["excitation"] = excitation_chunked(session, trajectory, n,
                                                  rec.chunks(("position_m", "force_applied_N")))
    if online is not None:
        exc = report.setdefault("excitation", {})
        exc["online"] = online
        # the general design (the electrical motor): its verdict over every parameter it
        # estimates comes from the estimator's used samples, and Theorem 2 reads that one
        exc |= online.get("verdict_over_all_parameters") or {}
    if n > 2:
        if has_params and controller in ARC_KINDS and rec.fits_whole():
            # Theorem 2: the decay rate of the parameter error, where the twin knows the truth.
            # The fit takes the whole run at once: a run past the whole-run limit has none.
            truth = rec.theta_true()
            if np.all(np.isfinite(truth)):
                from motor_twin.control.convergence import convergence_report

                report["convergence"] = convergence_report(
                    session, rec.view("t_s"), rec.theta(), truth, tuple(parameter_names),
                    bool(report["excitation"].get("persistently_exciting")),
                    report["metrics"]["e_final_max_m"])
    return report
