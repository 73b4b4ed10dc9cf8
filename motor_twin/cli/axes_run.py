"""``motor-twin run`` and ``compare`` on a session with several axes: every axis in one
lockstep loop (in-process, or one master on the bus), one row per axis, the contour error of
an XY path and the skew of a gantry; the recording, the health records and the report as a
one-axis run leaves them (``compare``: the whole session once per controller, in-process,
every axis under it, a table and a report only)."""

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

COMPARE_BUS_NOT_YET = ("axes: compare runs a session with several axes in-process only for now; add "
                       "--in-process (motor-twin run drives them over the bus)")


def check_axes_run(session, args, bus: bool = False) -> None:
    """Before anything runs: where a multi-axis session can run today (``bus``: over the bus
    too, one master driving every axis's node), and that its health store opens."""
    if not args.in_process and not bus:
        raise UsageError(COMPARE_BUS_NOT_YET)
    if args.in_process and getattr(args, "frames", None):
        raise UsageError("--frames needs the bus; drop --in-process")
    check_axes_health(session, args)


def cmd_run_axes(session, args) -> int:
    from motor_twin.control.tuning import gain_warning
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    check_axes_run(session, args, bus=True)
    for name, one in zip((a.name for a in session.axes), axis_sessions(session)):
        message = gain_warning(one)
        if message:
            print(f"motor-twin: axis {name}: {message}", file=sys.stderr)
    incomplete = IncompleteOutputs()
    names = [a.name for a in session.axes]
    telemetry = open_axes_rerun(args, session, names)
    observers = [[telemetry.streamer(label=axis_label(n))] for n in names] if telemetry else None
    try:
        if args.in_process:
            result = run_axes(session, clock=make_clock(session.clock), observers=observers)
        else:
            from motor_twin.runtime.hil import run_axes_over_bus

            result = run_axes_over_bus(session, frames=args.frames, frames_time=getattr(args, "frames_time", "virtual"),
                                       incomplete=incomplete, observers=observers)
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
    process carries one run: its batches then hold the GIL for ms inside the loop's process)."""
    modes = parse_rerun_modes(args.rerun, "--rerun") if args.rerun else parse_rerun_modes(
        session.telemetry.rerun, "telemetry.rerun")
    if not modes:
        return None
    from motor_twin.telemetry.axes_view import axes_layout
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    kinds = [s.controller.kind for s in axis_sessions(session)]
    params = PARAMETER_NAMES if any(k != "pid" for k in kinds) else ()
    return RerunTelemetry(modes, [axis_label(n) for n in names], params,
                          layout=axes_layout(session, names, params, bus=not args.in_process))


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
    line = _shared_bus_line(names, reports)
    if line:
        print(line)


def _shared_bus_line(names, reports) -> str | None:
    """One bus, several nodes: the load of all of them and each node's share (a node's PDOs,
    its heartbeat and EMCY; the SYNC and the master's heartbeat in the first node's share)."""
    drives = [r.get("drive") for r in reports]
    if not all(drives):
        return None                              # in-process: no bus
    d0 = drives[0]
    rates = (f"CAN FD {d0['bitrate'] / 1e6:g} / {d0['data_bitrate'] / 1e6:g} Mbit/s (PDOs in FD frames)"
             if d0.get("fd") else f"{d0['bitrate'] / 1e6:g} Mbit/s")
    total = sum(d["bus_load_pct"] for d in drives)
    lines = [f"bus {d0['bus']} at {rates}, {len(drives)} nodes: load {total:.1f} %, "
             f"{d0['frames']['sync']} SYNC"]
    lines += [f"  node {d['node_id']} ({n}): {d['bus_load_pct']:.1f} %, {d['frames']['tpdo']} TPDO / "
              f"{d['frames']['rpdo']} RPDO, {d['frames']['emcy']} EMCY, {d['frames']['unknown']} unknown"
              for n, d in zip(names, drives)]
    return "\n".join(lines)
