"""``motor-twin run`` and ``compare`` on a session with several axes: every axis in one
lockstep loop (in-process, or one master on the bus), one row per axis, the contour error of
an XY path and the skew of a gantry; the recording, the health records and the report as a
one-axis run leaves them (``compare``: the whole session once per controller, in-process or
over the bus, every axis under it, in one recording and one health store)."""

from __future__ import annotations

import sys

from drivers.base import DriveFault
from motor_twin.cli.axes_health import append_axes_health, check_axes_health
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.session_runs import _missed_warning
from motor_twin.cli.shared import (_clock_line, _end_outputs, _loop_line, bus_rates_text, close_rerun, estimates_lines,
                                    format_table)
from motor_twin.config import PARAMETER_NAMES, axis_sessions, parse_rerun_modes
from motor_twin.telemetry.axes_recording import summary_lines
from motor_twin.telemetry.schema import axis_label
from motor_twin.telemetry.incomplete import IncompleteOutputs
from motor_twin.telemetry.tables import within_columns

def check_axes_run(session, args) -> None:
    """Before anything runs: the flags that need the bus, and that the health store opens."""
    if args.in_process and getattr(args, "frames", None):
        raise UsageError("--frames needs the bus; drop --in-process")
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
    observers = None
    if telemetry is not None and telemetry.enabled:
        from motor_twin.telemetry.axes_view import TogetherSender, log_axes_start

        log_axes_start(telemetry.rec, session, names, [s.controller.kind for s in axis_sessions(session)])
        together = TogetherSender()
        observers = [[telemetry.streamer(label=axis_label(n), together=together)] for n in names]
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
            from motor_twin.telemetry.axes_view import log_axes_end

            node_ids = {n: r["node_id"] for n, r in result.report["axes"].items()}
            try:
                log_axes_end(telemetry.rec, session, result, node_ids)
            except Exception as exc:         # the runs are fine and their trees are written
                telemetry.warn(f"could not log the axes' description to the recording: {exc}")
    finally:
        close_rerun(telemetry, incomplete)
    health_error = None
    try:
        line = append_axes_health(session, args, result)
        if line:
            print(line)
    except OutputError as exc:
        health_error = str(exc)
    _end_outputs(args.report, result.report, incomplete, health_error)


def cmd_compare_axes(session, args, kinds: list[str]) -> int:
    """The whole session once per controller, every axis under it: in-process, or over the
    bus as ``run`` drives it (one master, every axis's node, the in-process virtual bus by
    default), one controller after the other. One recording (each controller's axes under
    ``<controller>/axes/...``, its path and skew beside them) and one health record per
    axis and controller."""
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    check_axes_run(session, args)
    names = [a.name for a in session.axes]
    incomplete = IncompleteOutputs()
    telemetry = open_compare_rerun(args, session, names, kinds)
    reports, results = [], []
    try:
        for kind in kinds:
            observers = None
            if telemetry is not None and telemetry.enabled:
                from motor_twin.telemetry.axes_view import TogetherSender, log_axes_start

                log_axes_start(telemetry.rec, session, names, [kind] * len(names), prefix=f"{kind}/")
                together = TogetherSender(prefix=f"{kind}/")
                observers = [[telemetry.streamer(label=f"{kind}/{axis_label(n)}", together=together)] for n in names]
            if args.in_process:
                result = run_axes(session, kind, clock=make_clock(session.clock), observers=observers)
            else:
                from motor_twin.runtime.hil import run_axes_over_bus

                result = run_axes_over_bus(session, kind, frames_time=getattr(args, "frames_time", "virtual"),
                                           incomplete=incomplete, observers=observers)
            results.append((kind, result))
            reports.append(result.report)
    except (DriveFault, KeyboardInterrupt) as exc:      # what ran is kept; the rest does not run
        partial = getattr(exc, "result", None)
        if partial is not None and partial.report["duration_s"] > 0:
            results.append((kinds[len(results)], partial))
            reports.append(partial.report)
        try:
            if reports:
                _print_compare(kinds[:len(reports)], reports)
                print("\n".join(within_columns(_ended_text(reports[-1]["ended"]) if reports[-1]["ended"] != "completed"
                                                else "compare interrupted between controllers")))
            _compare_outputs(args, session, results, telemetry, incomplete)
        except OutputError as out:          # the fault stays what the command ends with
            print(f"motor-twin: error: {out}", file=sys.stderr)
        raise
    except BaseException:
        close_rerun(telemetry, incomplete)
        raise
    _print_compare(kinds, reports)
    _compare_outputs(args, session, results, telemetry, incomplete)
    return 0


def open_compare_rerun(args, session, names, kinds):
    """The compare's one recording (None when off): a tree per controller and axis
    (``diarc/axes/x``), a tab per controller holding its run's tabs."""
    modes = parse_rerun_modes(args.rerun, "--rerun") if args.rerun else parse_rerun_modes(
        session.telemetry.rerun, "telemetry.rerun")
    if not modes:
        return None
    from motor_twin.telemetry.axes_view import compare_layout
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    params = PARAMETER_NAMES if any(k != "pid" for k in kinds) else ()
    return RerunTelemetry(modes, [f"{k}/{axis_label(n)}" for k in kinds for n in names], params,
                          layout=compare_layout(session, kinds, names, params, bus=not args.in_process))


def _compare_outputs(args, session, results, telemetry, incomplete: IncompleteOutputs) -> None:
    """What a compare of a multi-axis session leaves: the recording (each controller's axes'
    description with their nodes), one health record per axis and controller, the report."""
    try:
        if telemetry is not None and telemetry.enabled:
            from motor_twin.telemetry.axes_view import log_axes_end

            for kind, result in results:
                node_ids = {n: r["node_id"] for n, r in result.report["axes"].items()}
                try:
                    log_axes_end(telemetry.rec, session, result, node_ids, prefix=f"{kind}/")
                except Exception as exc:     # the runs are fine and their trees are written
                    telemetry.warn(f"could not log the axes' description of {kind} to the recording: {exc}")
    finally:
        close_rerun(telemetry, incomplete)
    health_error, lines = None, []
    for _, result in results:
        try:
            lines.append(append_axes_health(session, args, result))
        except OutputError as exc:
            health_error = str(exc)
            break
    appended = [line for line in lines if line and line.startswith("health records appended")]
    for line in appended or [line for line in lines if line][-1:]:     # PID's "nothing to record" only if all are
        print(line)
    runs = {"runs": [{"controller": k, **r.report} for k, r in results]}
    _end_outputs(args.report, runs, incomplete, health_error)


def _print_compare(kinds: list[str], reports: list[dict]) -> None:
    """The compare table of a multi-axis session: a row per axis and controller, then each
    controller's contour or skew line and, over the bus, its bus line."""
    rows = [(f"{name} ({kind})", r) for kind, rep in zip(kinds, reports) for name, r in rep["axes"].items()]
    print(format_table([r for _, r in rows], [label for label, _ in rows]))
    for line in estimates_lines([r for _, r in rows], [label for label, _ in rows]):
        print(line)
    for kind, rep in zip(kinds, reports):
        for line in summary_lines(rep):
            print(f"{kind}: {line}")
    for kind, rep in zip(kinds, reports):
        names = list(rep["axes"])
        line = _shared_bus_line(names, [rep["axes"][n] for n in names])
        if line:
            print(f"{kind}: {line}")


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
    # one clock paces every axis: a missed cycle holds every axis's last force, so the
    # warning names them all (a following-error fault of a loaded machine starts here)
    warning = _missed_warning({"clock": report.get("clock"), "rate_hz": report["rate_hz"],
                               "controller": ", ".join(labels)})
    if warning:
        print(f"motor-twin: warning: {warning}", file=sys.stderr)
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
    rates = bus_rates_text(d0)
    total = sum(d["bus_load_pct"] for d in drives)
    lines = [f"bus {d0['bus']} at {rates}, {len(drives)} nodes: load {total:.1f} %, "
             f"{d0['frames']['sync']} SYNC"]
    lines += [f"  node {d['node_id']} ({n}): {d['bus_load_pct']:.1f} %, {d['frames']['tpdo']} TPDO / "
              f"{d['frames']['rpdo']} RPDO, {d['frames']['emcy']} EMCY, {d['frames']['unknown']} unknown"
              for n, d in zip(names, drives)]
    return "\n".join(lines)
