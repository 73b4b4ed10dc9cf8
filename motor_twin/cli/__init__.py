"""The ``motor-twin`` command: parse, load the config, call a session. Nothing else."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from drivers.base import DriveFault
from drivers.protocol.eds import EdsError
from motor_twin.cli.cmd_compare import cmd_compare
from motor_twin.cli.cmd_run import cmd_run
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.parser import add_rerun_option, build_parser
from motor_twin.cli.session_runs import _missed_warning
from motor_twin.cli.shared import (_hex, _json_safe, _loop_line, _report_error, _session_from,
                                   _write_report, _writing, close_rerun, estimates_lines, format_table, open_rerun)
from motor_twin.config import ConfigError, describe, load_session
from motor_twin.control.trajectory import TrajectoryError
from motor_twin.runtime.bus import BusError, BusLost
from motor_twin.output_paths import incomplete_text, output_path_problem, take_incomplete
from motor_twin.runtime.session import default_trajectory
from motor_twin.telemetry.recorder import RecorderError
from motor_twin.sweep.cli import cmd_sweep

EXIT_RUN_FAILED = 1

EXIT_BAD_INPUT = 2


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
