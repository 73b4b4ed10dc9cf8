"""What run and compare share: the checks before the first session starts, one session (over
the bus or in-process), and what a session leaves behind (the table, the recording, the
frame log, the report), also when a fault or an interrupt ended it."""

from __future__ import annotations

import sys
from pathlib import Path

from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.health_record import append_health, check_health_target
from motor_twin.cli.shared import (_bus_line, _clock_line, _end_outputs, _loop_line, close_rerun, estimates_lines,
                                   format_table)
from motor_twin.control.tuning import gain_warning
from motor_twin.control.trajectory import default_trajectory, session_cycles
from motor_twin.runtime.session import run_session
from motor_twin.telemetry.incomplete import IncompleteOutputs
from motor_twin.telemetry.tables import within_columns


def _warn_about_gains(session) -> None:
    message = gain_warning(session)
    if message:
        print(f"motor-twin: {message}", file=sys.stderr)
    from motor_twin.cli.fault_hints import idle_tail_warning

    message = idle_tail_warning(session, default_trajectory(session))
    if message:
        print(f"motor-twin: warning: {message}", file=sys.stderr)
    change = session.motor.payload_change
    if change is not None:
        end_s = session_cycles(session, default_trajectory(session)) / session.rate_hz
        if change.at_s >= end_s:
            print(f"motor-twin: warning: motor.payload_change.at_s {change.at_s:g} s is not before the "
                  f"session ends ({end_s:g} s): the mass never changes; set at_s", file=sys.stderr)
        elif change.mass == session.motor.mass:
            print(f"motor-twin: warning: motor.payload_change.mass {change.mass:g} kg equals motor.mass: "
                  f"nothing changes at {change.at_s:g} s; set mass", file=sys.stderr)


def _check_where_it_runs(session, args) -> None:
    """Before any output is opened: an in-process run needs the twin; a run over the bus
    needs a bus it can use (electrical runs in-process whatever the flags say)."""
    if args.in_process and session.drive.kind != "twin":
        raise UsageError("--in-process runs the twin plant without a bus; it cannot drive a cia402 drive")
    if not args.in_process and session.motor.model == "rigid":
        from motor_twin.runtime.bus import check_bus_use

        check_bus_use(session)


def _check_inputs(session, args, kinds) -> None:
    """Every input a run reads, read and checked before any output is opened (the recording,
    the frame log, the report): a bad trajectory CSV or drive EDS must leave yesterday's
    files as they were. The run reads them again; they are small."""
    from motor_twin.control.registry import build_controller

    trajectory = default_trajectory(session)          # a CSV trajectory is read here
    check_health_target(session, args)                # the store opens, the axis has a name
    if session.drive.eds:
        from drivers.protocol.eds import import_eds

        import_eds(session.drive.eds, session.drive.node_id)
    for kind in kinds:
        build_controller(session, trajectory, kind)
    if not args.in_process and session.motor.model == "rigid":
        from motor_twin.runtime.bus_budget import check_bus_budget

        check_bus_budget(session)


def _run_one(session, args, incomplete: IncompleteOutputs, kind=None, label=None, observers=(), frames=None):
    """One session: over the configured bus (default) or in-process (``--in-process``).
    ``incomplete``: the command's outputs not written whole (the frame log notes itself)."""
    if session.motor.model == "electrical" and not args.in_process:
        if frames:
            raise UsageError("--frames: motor.model electrical runs in-process only (no bus)")
        print("motor-twin: note: motor.model electrical runs in-process: the twin's CiA 402 profile carries "
              "a force command, not a voltage", file=sys.stderr)
        args.in_process = True
    if args.in_process:
        from motor_twin.runtime.clock import make_clock

        return run_session(session, kind, label=label, observers=observers, clock=make_clock(session.clock))
    from motor_twin.runtime.hil import run_over_bus

    return run_over_bus(session, kind, frames=frames, label=label, observers=observers,
                        frames_time=getattr(args, "frames_time", "virtual"), incomplete=incomplete)


def _print_runs(reports: list[dict]) -> None:
    print(format_table(reports))
    for line in estimates_lines(reports):
        print(line)
    for r in reports:
        print(_loop_line(r))
        for line in (_bus_line(r), _clock_line(r)):
            if line:
                print(line)
        note = ((r.get("drive") or {}).get("pdo") or {}).get("note")
        if note:               # the mapping the drive runs with is not the one asked for
            print(f"motor-twin: note: node {r['drive']['node_id']}: {note}", file=sys.stderr)
        for warning in ((r.get("drive") or {}).get("warning"), _missed_warning(r)):
            if warning:
                print(f"motor-twin: warning: {warning}", file=sys.stderr)


MISSED_WARN_FRACTION = 0.01


def _missed_warning(r: dict) -> str | None:
    """A realtime run that missed more than 1 % of its cycles: its figures are the machine's."""
    c = r.get("clock") or {}
    run = c.get("cycles") or 0
    missed = c.get("missed") or 0
    if not run or missed <= MISSED_WARN_FRACTION * (run + missed):
        return None
    return (f"{r['controller']}: {missed} of {run + missed} cycles missed ({100 * missed / (run + missed):.1f} %): "
            f"this machine did not keep {r['rate_hz']:g} Hz, and a missed cycle holds the last force: the "
            f"tracking figures show the machine as much as the controller; try a quieter machine, a lower "
            f"rate_hz, or --clock lockstep")


def _partial(exc: BaseException):
    """The run a fault or an interrupt ended: its result, when the session could build one."""
    return getattr(exc, "result", None)


def _ended_line(report: dict, session) -> str | None:
    ended = report.get("ended", "completed")
    if ended == "completed":
        return None
    if ended == "interrupted":
        return "run interrupted: the figures above cover the cycles up to it"
    from motor_twin.cli.fault_hints import fault_hint

    return ("run ended in a drive fault: the figures above cover the cycles up to it; the drive is safe "
            f"({(report.get('drive') or {}).get('stopped') or 'stopped'}).\nwhat to try: "
            f"{fault_hint(ended[len('fault: '):], session)}")


def _outputs(args, results, telemetry, session, incomplete: IncompleteOutputs) -> None:
    """What a run leaves behind, also one a fault or an interrupt ended: the table, the
    recording, the frame log, the report (each ``ended``: completed, interrupted, fault: ...).
    Every file not written whole (noted in ``incomplete`` during the run or here) is named
    in one line at the end."""
    results = [r for r in results if r is not None and r.report is not None and r.report.get("metrics")]
    try:
        if results:
            _print_runs([r.report for r in results])
            for r in results:
                line = _ended_line(r.report, session)
                if line:
                    print("\n".join(within_columns(line)))
    finally:
        close_rerun(telemetry, incomplete)
    health_error = None
    if results:
        try:
            line = append_health(session, args, results)
            if line:
                print(line)
        except OutputError as exc:       # the runs are fine; the store did not take them
            health_error = str(exc)
    # the recording and the frame log (closed with the bus) are noted by now
    frames = getattr(args, "frames", None)
    if frames and Path(frames).exists() and frames not in incomplete:
        print(f"frames written to {frames}")
    reports = [r.report for r in results]
    payload = (reports[0] if args.command == "run" else {"runs": reports}) if reports else None
    _end_outputs(args.report, payload, incomplete, health_error)


def _outputs_after(exc, args, results, telemetry, session, incomplete: IncompleteOutputs) -> None:
    """The outputs of a run a fault or an interrupt ended: a failed write is its own line, and
    the fault stays what the command ends with."""
    try:
        _outputs(args, results, telemetry, session, incomplete)
    except OutputError as out:
        print(f"motor-twin: error: {out}", file=sys.stderr)
