"""The ``motor-twin`` command: parse, load the config, call a session. Nothing else."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from drivers.base import DriveFault
from drivers.protocol.eds import EdsError
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.parser import add_rerun_option, build_parser
from motor_twin.cli.shared import (_bus_line, _clock_line, _hex, _json_safe, _loop_line, _report_error, _session_from,
                                   _write_report, _writing, close_rerun, estimates_lines, format_table, open_rerun)
from motor_twin.config import (CONTROLLER_KINDS, ConfigError, check_controller_for_model,
                               controllers_for, describe, load_session)
from motor_twin.control.trajectory import TrajectoryError
from motor_twin.control.tuning import gain_warning
from motor_twin.runtime.bus import BusError, BusLost
from motor_twin.output_paths import incomplete_text, output_path_problem, take_incomplete
from motor_twin.runtime.session import default_trajectory, run_session, session_cycles
from motor_twin.telemetry.recorder import RecorderError
from motor_twin.sweep.cli import cmd_sweep

EXIT_RUN_FAILED = 1

EXIT_BAD_INPUT = 2


def _parse_controllers(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in kinds if k not in CONTROLLER_KINDS]
    if bad or not kinds:
        raise UsageError(f"--controllers: {bad[0] if bad else text!r} is not a controller; "
                         f"choose from {', '.join(CONTROLLER_KINDS)}")
    twice = next((k for i, k in enumerate(kinds) if k in kinds[:i]), None)
    if twice:
        raise UsageError(f"--controllers: {twice} is given twice; each controller runs once")
    return kinds


def _warn_about_gains(session) -> None:
    message = gain_warning(session)
    if message:
        print(f"motor-twin: {message}", file=sys.stderr)
    from motor_twin.fault_hints import idle_tail_warning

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
    if session.drive.eds:
        from drivers.protocol.eds import import_eds

        import_eds(session.drive.eds, session.drive.node_id)
    for kind in kinds:
        build_controller(session, trajectory, kind)
    if not args.in_process and session.motor.model == "rigid":
        from motor_twin.runtime.drives import check_bus_budget
        from motor_twin.runtime.timing import BusTiming

        check_bus_budget(session, BusTiming(session.bus.bitrate, session.bus.worst_case_stuffing))


def _run_one(session, args, kind=None, label=None, observers=(), frames=None):
    """One session: over the configured bus (default) or in-process (``--in-process``)."""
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
                        frames_time=getattr(args, "frames_time", "virtual"))


def _print_runs(reports: list[dict]) -> None:
    print(format_table(reports))
    for line in estimates_lines(reports):
        print(line)
    for r in reports:
        print(_loop_line(r))
        for line in (_bus_line(r), _clock_line(r)):
            if line:
                print(line)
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
    from motor_twin.fault_hints import fault_hint

    return ("run ended in a drive fault: the figures above cover the cycles up to it; the drive is safe "
            f"({(report.get('drive') or {}).get('stopped') or 'stopped'}).\nwhat to try: "
            f"{fault_hint(ended[len('fault: '):], session)}")


def cmd_run(args) -> int:
    session = _session_from(args, [f"controller.kind={args.controller}"] if args.controller else [])
    if args.frames and args.in_process:
        raise UsageError("--frames needs the bus; drop --in-process")
    _check_where_it_runs(session, args)
    _check_inputs(session, args, [session.controller.kind])
    _warn_about_gains(session)
    # realtime: Rerun's encoding would hold the GIL for ms in the loop's process; a child does it
    telemetry = open_rerun(args, session, [session.controller.kind], process=session.clock == "realtime")
    try:
        result = _run_one(session, args, observers=[telemetry.streamer()] if telemetry else (),
                          frames=args.frames)
    except (DriveFault, KeyboardInterrupt) as exc:
        _outputs_after(exc, args, [_partial(exc)], telemetry, session)
        raise
    except BaseException:
        close_rerun(telemetry)
        raise
    _outputs(args, [result], telemetry, session)
    return 0


def _outputs(args, results, telemetry, session) -> None:
    """What a run leaves behind, also one a fault or an interrupt ended: the table, the
    recording, the frame log, the report (each ``ended``: completed, interrupted, fault: ...)."""
    results = [r for r in results if r is not None and r.report is not None and r.report.get("metrics")]
    try:
        if results:
            _print_runs([r.report for r in results])
            for r in results:
                line = _ended_line(r.report, session)
                if line:
                    print(line)
    finally:
        close_rerun(telemetry)
    failed = take_incomplete()           # the recording, the frame log (closed with the bus)
    frames = getattr(args, "frames", None)
    if frames and Path(frames).exists() and all(p != frames for p, _ in failed):
        print(f"frames written to {frames}")
    if results:
        reports = [r.report for r in results]
        try:
            _write_report(args.report, reports[0] if args.command == "run" else {"runs": reports})
        except OutputError:
            failed.append((args.report, _report_error.pop()))
    if failed:
        raise OutputError(incomplete_text(failed))


def _outputs_after(exc, args, results, telemetry, session) -> None:
    """The outputs of a run a fault or an interrupt ended: a failed write is its own line, and
    the fault stays what the command ends with."""
    try:
        _outputs(args, results, telemetry, session)
    except OutputError as out:
        print(f"motor-twin: error: {out}", file=sys.stderr)


def cmd_compare(args) -> int:
    session = _session_from(args)
    if args.controllers is None:
        kinds = list(controllers_for(session.motor.model))
    else:
        kinds = _parse_controllers(args.controllers)
        for kind in kinds:
            check_controller_for_model(kind, session.motor.model, "--controllers")
    _check_where_it_runs(session, args)
    _check_inputs(session, args, kinds)
    _warn_about_gains(session)
    # one recording, one entity tree per controller: the runs overlay in the same plots
    telemetry = open_rerun(args, session, kinds, process=session.clock == "realtime")
    results = []
    try:
        for kind in kinds:
            observers = [telemetry.streamer(label=kind)] if telemetry else ()
            results.append(_run_one(session, args, kind, label=kind, observers=observers))
    except (DriveFault, KeyboardInterrupt) as exc:     # what ran is kept; the rest does not run
        _outputs_after(exc, args, results + [_partial(exc)], telemetry, session)
        raise
    except BaseException:
        close_rerun(telemetry)
        raise
    _outputs(args, results, telemetry, session)    # "recording written to ..." after the table, as in run
    return 0


def cmd_drive(args) -> int:
    import signal
    import threading

    from motor_twin.runtime.hil import serve_drive

    session = _session_from(args)
    if session.drive.eds:                # read before the frame log or recording is opened
        from drivers.protocol.eds import import_eds

        import_eds(session.drive.eds, session.drive.node_id)
    stop = threading.Event()
    ended = {"by": "completed"}
    telemetry = open_rerun(args, session, ["drive"])
    monitor = None
    if telemetry is not None:
        from motor_twin.telemetry.drive_monitor import DriveMonitor

        def monitor(twin):
            return DriveMonitor(telemetry, twin)

    def ready(twin, where):
        print(f"twin drive node {twin.node_id} on {where} at {session.bus.bitrate} bit/s, {session.clock} "
              f"({'Ctrl-C to stop' if args.duration is None else f'for {args.duration:g} s'})", flush=True)
        if args.duration is not None:
            timer = threading.Timer(args.duration, stop.set)
            timer.daemon = True               # Ctrl-C before the time is up must not wait for it
            timer.start()

    def interrupted(signum, frame):           # Ctrl-C and SIGTERM: stop serving, then report
        ended["by"] = "interrupted"
        stop.set()

    previous = {sig: signal.signal(sig, interrupted) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        stats = serve_drive(session, stop, frames=args.frames, ready=ready, monitor=monitor)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        close_rerun(telemetry)
    lost = stats.pop("bus_lost", None)
    if lost:
        ended["by"] = "bus lost"
        stats["bus_lost"] = lost
    stats["ended"] = ended["by"]
    f = stats["frames"]
    print(f"drive stopped ({ended['by']}): NMT {stats['nmt']}, {stats['state']}; {f['sync']} SYNC, {f['rpdo']} RPDO, "
          f"{f['tpdo']} TPDO, {f['sdo']} SDO, {f['emcy']} EMCY, {f['ignored']} ignored, {f['malformed']} malformed")
    for fault in stats["faults"]:
        print(f"fault at {fault['t_s']:.4f} s: EMCY {fault['emcy']} {fault['text']}")
    failed = take_incomplete()           # the frame log (closed with the bus), the recording
    try:
        _write_report(args.report, stats)
    except OutputError:
        failed.append((args.report, _report_error.pop()))
    if failed:
        if lost:
            print(f"motor-twin: error: {incomplete_text(failed)}", file=sys.stderr)
        else:
            raise OutputError(incomplete_text(failed))
    if lost:                             # everything above is written; then the one line
        raise BusLost(lost)
    return 0


def cmd_check(args) -> int:
    session = load_session(args.session, args.overrides)
    default_trajectory(session)          # a CSV trajectory is read and checked here too
    if session.drive.eds:                # so is a drive's EDS
        from drivers.protocol.eds import import_eds

        import_eds(session.drive.eds, session.drive.node_id)
    if session.motor.model == "rigid":  # and the bus it would run on (electrical runs in-process)
        from motor_twin.runtime.bus import check_bus_use

        check_bus_use(session)
    for key, value in describe(session):
        print(f"{key:<48} {value}")
    print(f"{args.session}: valid")
    if args.drive:
        _check_live_drive(session)
    return 0


def _check_live_drive(session) -> None:
    from motor_twin.runtime.bus import describe as where
    from motor_twin.runtime.scan import check_drive

    master = check_drive(session)             # a DriveFault (exit 1) names what does not fit
    f, plan = master.facts, master.plan
    ident = f.identity
    print(f"drive: node {master.node_id} on {where(session.bus)}: device type 0x{f.device_type:08X}, vendor "
          f"{_hex(ident.get('vendor id'))}, product {_hex(ident.get('product code'))}, revision "
          f"{_hex(ident.get('revision number'))} (as {master.eds_path} says)")
    modes = "not given (0x6502 missing)" if f.supported_modes is None else f"0x{f.supported_modes:08X}, CST supported"
    print(f"drive: modes {modes}; rated force 0x6076 = {f.rated_force_N:g} N")
    unit = ("not given (0x60A8 missing)" if f.metres_per_unit is None
            else f"{f.metres_per_unit:g} m = encoder.resolution")
    per_inc = "" if f.units_per_increment is None else f"; {f.units_per_increment:g} units per encoder increment"
    print(f"drive: position unit {unit}{per_inc}")
    for kind, maps in (("TPDO", plan.tpdos), ("RPDO", plan.rpdos)):
        for m in maps:
            print(f"drive: {m.name} (0x{m.cob_id:03X}, {'as the drive has it' if plan.mode == 'keep' else 'to be written'}): "
                  + ", ".join(f"0x{e.index:04X}" for e in m.entries))
    for note in f.notes + ([plan.note] if plan.note else []):
        print(f"drive: note: {note}")
    print(f"drive: node {master.node_id} fits {session.drive.eds or 'the twin EDS'}: the session can run on it")


def cmd_twin_config(args) -> int:
    from motor_twin.telemetry.recording import read_recording
    from motor_twin.telemetry.twin_config import TwinConfigError, write_twin_config

    problem = output_path_problem(args.output)
    if problem:
        raise UsageError(f"-o {args.output}: {problem}")
    runs = read_recording(args.recording)
    if args.run:
        chosen = [r for r in runs if r.label == args.run]
        if not chosen:
            raise UsageError(f"--run: {args.run!r} is not a run of {args.recording}; it has "
                             f"{', '.join(r.label for r in runs)}")
    else:
        chosen = [r for r in runs if r.meta["controller"] in ("diarc", "iarc")] or runs
    try:
        final = write_twin_config(chosen[0], args.output)
    except TwinConfigError as exc:
        raise UsageError(str(exc)) from None
    print(f"twin of {args.recording} ({chosen[0].label}) written to {args.output}: "
          + ", ".join(f"{k} {v:.4g}" for k, v in final.items()))
    print(f"predict that axis: motor-twin compare {args.output}")
    return 0


def cmd_scan(args) -> int:
    from motor_twin.runtime.bus import describe as where
    from motor_twin.runtime.scan import scan_bus

    session = load_session(args.session, args.overrides)
    nodes = scan_bus(session)
    if not nodes:
        print(f"no node answered on {where(session.bus)} (heartbeat or SDO 0x1000 within 0.8 s); check "
              f"bus.interface, bus.channel, bus.bitrate and the drive's power")
        return 1
    for n in nodes:
        dt = n["device_type"]
        profile = f" (CiA {dt & 0xFFFF})" if dt is not None else ""
        print(f"node {n['node_id']:3d}: device type {_hex(dt)}{profile}, vendor {_hex(n['vendor_id'])}, product "
              f"{_hex(n['product_code'])}, revision {_hex(n['revision'])}, NMT {n['nmt']}")
    return 0


def cmd_inspect(args) -> int:
    from motor_twin.telemetry.recording import read_recording
    from motor_twin.telemetry.export import write_csv, write_parquet

    runs = [run for path in args.recordings for run in read_recording(path)]
    for run in runs:
        m = run.meta
        state = ("complete" if run.summary.get("completed")
                 else f"ended early ({run.summary.get('ended_by') or 'the session raised'})")
        who = run.label if run.label == m["controller"] else f"{run.label} ({m['controller']})"
        print(f"{run.source}: {who} at {m['rate_hz']:g} Hz, {run.count} cycles "
              f"({run.count / m['rate_hz']:g} s), trajectory {m['config']['trajectory']['kind']}, "
              f"{len(run.events)} events, {state}")
    several_files = len(args.recordings) > 1
    labels = [f"{Path(r.source).stem}:{r.label}" if several_files else r.label for r in runs]
    reports = [r.report() for r in runs]
    print(format_table(reports, labels))
    for line in estimates_lines(reports, labels):
        print(line)
    for r, label in zip(reports, labels):
        print(_loop_line(r, label))
    _write_report(args.report, reports[0] if len(reports) == 1 else {"runs": reports})
    if args.csv:
        _writing("csv", args.csv, lambda: write_csv(args.csv, runs))
        print(f"signals written to {args.csv}")
    if args.parquet:
        _writing("parquet", args.parquet, lambda: write_parquet(args.parquet, runs))
        print(f"signals written to {args.parquet}")
    return 0


def cmd_report(args) -> int:
    from motor_twin.telemetry.report_html import write_report

    for flag, path in (("-o", args.output), ("--png", args.png)):
        problem = path and output_path_problem(path)
        if problem:
            raise UsageError(f"{flag} {path}: {problem}")
    if args.png and Path(args.png).exists() and not Path(args.png).is_dir():
        raise UsageError(f"--png {args.png}: not a directory")
    command = "motor-twin report " + " ".join(args.recordings)
    try:
        report = write_report(args.recordings, args.output, args.png, command=command)
    except OSError as exc:
        raise UsageError(f"cannot write the report: {exc.strerror or exc}") from None
    print(f"report of {len(report.runs)} run{'s' if len(report.runs) != 1 else ''} written to {args.output}")
    if args.png:
        print(f"plots written to {args.png}/ as PNG")
    return 0


COMMANDS = {"report": cmd_report, "run": cmd_run, "compare": cmd_compare, "check": cmd_check, "inspect": cmd_inspect,
            "scan": cmd_scan, "twin-config": cmd_twin_config,
            "drive": cmd_drive}
COMMANDS["sweep"] = cmd_sweep           # motor_twin/sweep/cli.py


def _bad_input_errors() -> tuple[type[Exception], ...]:
    errors: list[type[Exception]] = [ConfigError, TrajectoryError, UsageError, BusError, EdsError]
    # Only if already imported: `off` and `check` must not pay for importing Rerun.
    rs = sys.modules.get("motor_twin.telemetry.rerun_sink")
    rd = sys.modules.get("motor_twin.telemetry.recording")
    if rs is not None:
        errors.append(rs.TelemetryError)
    if rd is not None:
        errors.append(rd.RecordingError)
    return tuple(errors)


OUTPUT_FLAGS = ("report", "csv", "parquet", "frames")


def _check_output_paths(args) -> None:
    """Refuse an output file that cannot be written before any run starts: a session must
    not be lost to a typo in where its report goes."""
    for flag in OUTPUT_FLAGS:
        path = getattr(args, flag, None)
        if path:
            problem = output_path_problem(path)
            if problem:
                raise UsageError(f"--{flag} {path}: {problem}")


def _stdout_reader_gone() -> bool:
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):   # no poll() here, or no real stdout:
        return False                                # not provably ours, so not hidden


def main(argv: list[str] | None = None) -> int:
    # SIGTERM (a service manager, `kill`) ends a run as Ctrl-C does: the axis is stopped and
    # every output written; neither lands inside a frame's read or write (runtime.interrupts)
    from motor_twin.runtime import interrupts

    previous = interrupts.install()
    try:
        return _main(argv)
    finally:
        interrupts.restore(previous)


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        _check_output_paths(args)
        rc = COMMANDS[args.command](args)
        sys.stdout.flush()               # a closed pipe shows here, where it is handled
        return rc
    except DriveFault as exc:
        print(f"motor-twin: drive: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except BusLost as exc:               # the bus failed mid-run: the run failed, the input was fine
        print(f"motor-twin: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except OutputError as exc:           # a full disk: the input was fine, the outputs are not whole
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except RecorderError as exc:         # the run's own store (TMPDIR) failed: its report cannot be built
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except BrokenPipeError:              # `motor-twin check ... | head`: the reader left
        if not _stdout_reader_gone():
            raise                        # a broken pipe elsewhere (a bus, a socket) is not ours to hide
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())   # no second error when Python flushes stdout
        return 1
    except Exception as exc:
        if not isinstance(exc, _bad_input_errors()):
            raise
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("motor-twin: interrupted", file=sys.stderr)
        return 130
