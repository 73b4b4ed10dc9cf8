"""``motor-twin drive``: the twin drive node alone on the configured bus, for a master elsewhere
(``--nodes``: several nodes, one process)."""

from __future__ import annotations

import dataclasses
import sys

from motor_twin.config import ConfigError

from motor_twin.cli.errors import OutputError
from motor_twin.cli.shared import _session_from, _write_report, close_rerun, open_rerun
from motor_twin.runtime.bus import BusLost
from motor_twin.telemetry.incomplete import IncompleteOutputs


def cmd_drive(args) -> int:
    import signal
    import threading

    from motor_twin.runtime.hil import serve_drives

    session = _session_from(args)
    before_step = None
    if session.axes:                     # every axis's node, with its own motor; the gantry's beam
        from motor_twin.config import axis_names, axis_sessions
        from motor_twin.plant.coupling import BeamCoupling

        if args.nodes:
            raise ConfigError("--nodes: the session's axes name their nodes (axes[].drive.node_id); drop --nodes")
        sessions = axis_sessions(session)
        if session.gantry is not None:
            index = {name: j for j, name in enumerate(axis_names(session))}
            before_step = BeamCoupling(session.gantry, index[session.gantry.axes[0]],
                                       index[session.gantry.axes[1]]).before_step
    else:
        sessions = [dataclasses.replace(session, drive=dataclasses.replace(session.drive, node_id=node))
                    for node in node_ids(args.nodes, session.drive.node_id)]
    if session.drive.eds:                # read before the frame log or recording is opened
        from drivers.protocol.eds import import_eds

        for s in sessions:
            import_eds(s.drive.eds, s.drive.node_id)
    stop = threading.Event()
    ended = {"by": "completed"}
    telemetry = open_rerun(args, session, ["drive"])
    if telemetry is not None and len(sessions) > 1:
        close_rerun(telemetry, IncompleteOutputs())
        raise ConfigError("--rerun: the drive monitor watches one node; serve several --nodes without it")
    monitor = None
    if telemetry is not None:
        from motor_twin.telemetry.drive_monitor import DriveMonitor

        def monitor(twin):
            return DriveMonitor(telemetry, twin)

    timed = []

    def ready(twin, where):
        fd = f" (CAN FD, data phase {session.bus.data_bitrate} bit/s)" if session.bus.fd else ""
        print(f"twin drive node {twin.node_id} on {where} at {session.bus.bitrate} bit/s{fd}, {session.clock} "
              f"({'Ctrl-C to stop' if args.duration is None else f'for {args.duration:g} s'})", flush=True)
        if args.duration is not None and not timed:       # (called once per node: one timer)
            timed.append(True)
            timer = threading.Timer(args.duration, stop.set)
            timer.daemon = True               # Ctrl-C before the time is up must not wait for it
            timer.start()

    def say(text):                            # as it happens, on the terminal's error stream
        print(f"motor-twin: drive: {text}", file=sys.stderr, flush=True)

    def interrupted(signum, frame):           # Ctrl-C and SIGTERM: stop serving, then report
        ended["by"] = "interrupted"
        stop.set()

    incomplete = IncompleteOutputs()          # the frame log, the recording, the report: what failed
    previous = {sig: signal.signal(sig, interrupted) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        every = serve_drives(sessions, stop, frames=args.frames, ready=ready, monitor=monitor, say=say,
                             incomplete=incomplete, before_step=before_step)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        close_rerun(telemetry, incomplete)
    lost = None
    for stats in every:
        lost = stats.pop("bus_lost", None) or lost
    if lost:
        ended["by"] = "bus lost"
    for stats in every:
        if lost:
            stats["bus_lost"] = lost
        stats["ended"] = ended["by"]
        f = stats["frames"]
        who = f"node {stats['node_id']} " if len(every) > 1 else ""
        print(f"drive {who}stopped ({ended['by']}): NMT {stats['nmt']}, {stats['state']}\n"
              f"  frames: {f['sync']} SYNC, {f['rpdo']} RPDO, {f['tpdo']} TPDO, {f['sdo']} SDO, {f['emcy']} EMCY, "
              f"{f['ignored']} ignored, {f['malformed']} malformed")
        for fault in stats["faults"]:
            print(f"fault at {fault['t_s']:.4f} s: EMCY {fault['emcy']} {fault['text']}")
    report = every[0] if len(every) == 1 else {"nodes": every, "ended": ended["by"]}
    try:
        _write_report(args.report, report, incomplete)
    except OutputError:
        pass                             # noted: named below with the frame log and the recording
    if incomplete:
        if lost:
            print(f"motor-twin: error: {incomplete.line()}", file=sys.stderr)
        else:
            raise OutputError(incomplete.line())
    if lost:                             # everything above is written; then the one line
        raise BusLost(lost)
    return 0


def node_ids(text: str | None, default: int) -> list[int]:
    """``--nodes 1,2,3``: distinct CANopen node ids 1-127; without it the session's own."""
    if text is None:
        return [default]
    try:
        ids = [int(part) for part in text.split(",")]
    except ValueError:
        ids = []
    if not ids or any(not 1 <= n <= 127 for n in ids) or len(set(ids)) != len(ids):
        raise ConfigError(f"--nodes: {text!r}; give distinct node ids 1-127 separated by commas, e.g. 1,2")
    return ids
