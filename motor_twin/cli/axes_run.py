"""``motor-twin run`` and ``compare`` on a session with several axes: every axis in one
lockstep loop, in-process, one row per axis, the contour error of an XY path and the skew of
a gantry (``compare``: the whole session once per controller, every axis under it)."""

from __future__ import annotations

import sys

from drivers.base import DriveFault
from motor_twin.cli.axes_health import append_axes_health, check_axes_health
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.shared import _clock_line, _loop_line, _write_report, close_rerun, estimates_lines, format_table
from motor_twin.config import PARAMETER_NAMES, axis_sessions, parse_rerun_modes
from motor_twin.telemetry.axes_recording import summary_lines
from motor_twin.telemetry.schema import axis_label
from motor_twin.telemetry.incomplete import IncompleteOutputs
from motor_twin.telemetry.tables import within_columns

BUS_NOT_YET = ("axes: a session with several axes runs in-process only for now; add --in-process "
               "(one master driving several nodes over the bus is not connected yet)")


def check_axes_run(session, args) -> None:
    """Before anything runs: where a multi-axis session can run today, and that its health
    store opens."""
    if not args.in_process:
        raise UsageError(BUS_NOT_YET)
    check_axes_health(session, args)


def cmd_run_axes(session, args) -> int:
    from motor_twin.control.tuning import gain_warning
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    check_axes_run(session, args)
    for name, one in zip((a.name for a in session.axes), axis_sessions(session)):
        message = gain_warning(one)
        if message:
            print(f"motor-twin: axis {name}: {message}", file=sys.stderr)
    incomplete = IncompleteOutputs()
    names = [a.name for a in session.axes]
    telemetry = open_axes_rerun(args, session, names)
    observers = [[telemetry.streamer(label=axis_label(n))] for n in names] if telemetry else None
    try:
        result = run_axes(session, clock=make_clock(session.clock), observers=observers)
    except (DriveFault, KeyboardInterrupt) as exc:
        partial = getattr(exc, "result", None)
        try:
            if partial is not None and partial.report["duration_s"] > 0:
                print_axes(partial.report)
                print("\n".join(within_columns(_ended_text(partial.report["ended"]))))
                _axes_outputs(args, session, partial, telemetry, incomplete)
            else:
                close_rerun(telemetry, incomplete)
        except OutputError as out:          # the fault stays what the command ends with
            print(f"motor-twin: error: {out}", file=sys.stderr)
        raise
    except BaseException:
        close_rerun(telemetry, incomplete)
        raise
    print_axes(result.report)
    _axes_outputs(args, session, result, telemetry, incomplete)
    return 0


def open_axes_rerun(args, session, names):
    """The run's Rerun telemetry (None when off), as a one-axis run's (``--rerun`` replaces
    telemetry.rerun), with one entity tree per axis and the multi-axis layout. The streams
    run in this process's threads, also under a realtime clock (the one-axis run's child
    process carries one run)."""
    modes = parse_rerun_modes(args.rerun, "--rerun") if args.rerun else parse_rerun_modes(
        session.telemetry.rerun, "telemetry.rerun")
    if not modes:
        return None
    from motor_twin.telemetry.axes_view import axes_layout
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    kinds = [s.controller.kind for s in axis_sessions(session)]
    params = PARAMETER_NAMES if any(k != "pid" for k in kinds) else ()
    return RerunTelemetry(modes, [axis_label(n) for n in names], params,
                          layout=axes_layout(session, names, params))


def _axes_outputs(args, session, result, telemetry, incomplete: IncompleteOutputs) -> None:
    """What a multi-axis run leaves behind (also one a fault or an interrupt ended): the
    recording with what the axes did together, the health records, the report."""
    try:
        if telemetry is not None and telemetry.enabled:
            from motor_twin.telemetry.axes_view import log_axes_together

            node_ids = {n: r["node_id"] for n, r in result.report["axes"].items()}
            try:
                log_axes_together(telemetry.rec, session, result, node_ids)
            except Exception as exc:         # the runs are fine and their trees are written
                telemetry.warn(f"could not log the XY path / skew to the recording: {exc}")
    finally:
        close_rerun(telemetry, incomplete)
    health_error = None
    try:
        line = append_axes_health(session, args, result)
        if line:
            print(line)
    except OutputError as exc:
        health_error = str(exc)
    try:
        _write_report(args.report, result.report, incomplete)
    except OutputError:
        pass                                 # noted: named below with the others
    if incomplete:
        if health_error:
            print(f"motor-twin: error: {health_error}", file=sys.stderr)
        raise OutputError(incomplete.line())
    if health_error:
        raise OutputError(health_error)


def cmd_compare_axes(session, args, kinds: list[str]) -> int:
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    # one recording and one health history per axis and controller is not laid out yet:
    # refused before anything runs rather than silently left out
    if (args.rerun and parse_rerun_modes(args.rerun, "--rerun")) or (
            not args.rerun and parse_rerun_modes(session.telemetry.rerun, "telemetry.rerun")):
        raise UsageError("--rerun: compare does not record a session with several axes yet; record each "
                         "controller with motor-twin run FILE --in-process --controller KIND --rerun save=PATH")
    if getattr(args, "health", None) or session.health.store:
        raise UsageError("health.store: compare keeps no health record of a session with several axes yet; "
                         "use motor-twin run FILE --in-process --health STORE")
    check_axes_run(session, args)
    incomplete = IncompleteOutputs()
    reports = []
    for kind in kinds:
        reports.append(run_axes(session, kind, clock=make_clock(session.clock)).report)
    rows = [(f"{name} ({kind})", r) for kind, rep in zip(kinds, reports) for name, r in rep["axes"].items()]
    print(format_table([r for _, r in rows], [label for label, _ in rows]))
    for line in estimates_lines([r for _, r in rows], [label for label, _ in rows]):
        print(line)
    for kind, rep in zip(kinds, reports):
        for line in summary_lines(rep):
            print(f"{kind}: {line}")
    _write_report(args.report, {"runs": [{"controller": k, **rep} for k, rep in zip(kinds, reports)]}, incomplete)
    return 0


def _ended_text(ended: str) -> str:
    if ended == "interrupted":
        return "run interrupted: the figures above cover the cycles up to it"
    return f"run ended in a drive fault ({ended[len('fault: '):]}): the figures above cover the cycles up to it"


def print_axes(report: dict) -> None:
    """The terminal table of a multi-axis run: a row per axis, then the contour error and
    the skew, then each axis's loop line."""
    names = list(report["axes"])
    reports = [report["axes"][n] for n in names]
    labels = [f"{n} ({r['controller']})" for n, r in zip(names, reports)]
    print(format_table(reports, labels))
    for line in estimates_lines(reports, labels):
        print(line)
    for line in summary_lines(report):
        print(line)
    for r, label in zip(reports, labels):
        print(_loop_line(r, label))
        if r.get("ended", "completed").startswith("stopped"):
            print(f"  axis {r['axis']} {r['ended']}")
    line = _clock_line(report)
    if line:
        print(line)
