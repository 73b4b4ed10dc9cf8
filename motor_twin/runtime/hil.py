"""Sessions over the CAN bus: the controller through the CiA 402 master, and the twin node alone.

``run_over_bus``: the drive ``drive.kind`` names (``motor_twin.runtime.drives``) on the
configured bus, in the session's loop. ``serve_drive``: the twin node alone, for a
controller in another process or a third-party master (``motor-twin drive``).
"""

from __future__ import annotations

import threading
from contextlib import ExitStack

import can

from drivers.twin.node import TwinNode
from drivers.twin.node_group import TwinGroup
from motor_twin.config import ConfigError
from motor_twin.runtime.bus import BusError, BusLost, bus_lost_text, check_bus_use, describe, open_bus
from motor_twin.runtime.clock import make_clock
from motor_twin.runtime.drives import check_shared_bus, open_drives
from motor_twin.runtime.frames import FrameLog
from motor_twin.runtime.session import run_session


def run_over_bus(session, kind=None, frames: str | None = None, label=None, observers=(), frames_time="virtual",
                 clock_method: str = "hybrid", incomplete=None):
    """``incomplete``: the command's ``telemetry.incomplete.IncompleteOutputs``, where the
    frame log names itself if its writes failed (see ``FrameLog``)."""
    def run(setups, clock):
        return run_session(session, kind, drive=setups[0].drive, probe=setups[0].probe, label=label,
                           observers=observers, clock=clock)

    return _on_the_bus(session, [session], run, frames, frames_time, clock_method, incomplete)


def run_axes_over_bus(session, kind=None, frames: str | None = None, frames_time="virtual",
                      clock_method: str = "hybrid", incomplete=None, observers=None):
    """A session with several axes on the configured bus: one master drives every axis's node
    (``open_drives``: one SYNC per cycle, ``axes_stop`` as the session says) in the multi-axis
    loop (``motor_twin.runtime.axes.run_axes``); the twin nodes, where ``drive.kind`` is twin,
    in this process, the gantry's beam coupling their plants on each SYNC. ``observers``: one
    list per axis, as ``run_axes`` takes them."""
    from motor_twin.config import axis_names, axis_sessions
    from motor_twin.plant.coupling import BeamCoupling
    from motor_twin.runtime.axes import run_axes

    before_step = None
    if session.gantry is not None:
        index = {name: j for j, name in enumerate(axis_names(session))}
        before_step = BeamCoupling(session.gantry, index[session.gantry.axes[0]],
                                   index[session.gantry.axes[1]]).before_step

    def run(setups, clock):
        return run_axes(session, kind, drives=[s.drive for s in setups], probes=[s.probe for s in setups],
                        clock=clock, observers=observers)

    return _on_the_bus(session, axis_sessions(session), run, frames, frames_time, clock_method, incomplete,
                       axes_stop=session.axes_stop, before_step=before_step)


def _on_the_bus(session, sessions, run, frames, frames_time, clock_method, incomplete, **drives_options):
    """``run(setups, clock)`` with every axis's drive open on the configured bus (``open_drives``),
    the bus and the frame log closed on the way out."""
    with ExitStack() as stack:
        setups = open_drives(sessions, stack, frames=frames, frames_time=frames_time, incomplete=incomplete,
                             **drives_options)
        try:
            return run(setups, make_clock(session.clock, clock_method))
        except can.CanError as exc:
            # The bus opened, so this is the bus failing mid-run (e.g. `ip link set vcan0 down`:
            # ENETDOWN from send or recv), not bad input. Raised inside the stack: the frame log
            # is complete on disk before the one line is printed.
            drive = setups[0].drive
            sync = drive.stats()["frames"]["sync"] if hasattr(drive, "stats") else 0
            raise BusLost(bus_lost_text(session.bus, exc, f"after {sync} SYNC")) from None


def serve_drive(session, stop: threading.Event, frames: str | None = None, ready=None,
                monitor=None, say=None, incomplete=None) -> dict:
    """Run the twin node alone on the configured bus until ``stop`` is set; its stats.

    ``session.clock`` is the node's: lockstep moves the motor one cycle period per SYNC,
    whatever the wall clock does. ``monitor(twin)``, if given, returns a context manager
    that watches the node while it serves (the Rerun drive monitor). ``say(text)``, if given,
    gets each line the node has for its user as it happens (a lost master). ``incomplete``:
    as in ``run_over_bus``.

    A bus that fails while serving (an interface taken down) ends the serving like a stop:
    the stats come back with ``bus_lost`` (one line) for the caller to report and fail on."""
    return serve_drives([session], stop, frames=frames, ready=ready, monitor=monitor, say=say,
                        incomplete=incomplete)[0]


def serve_drives(sessions, stop: threading.Event, frames: str | None = None, ready=None,
                 monitor=None, say=None, incomplete=None, before_step=None) -> list[dict]:
    """The twin nodes of ``sessions`` (one bus section, a node id each) served by this one
    process until ``stop`` is set, as ``serve_drive`` serves one; their stats, in order.
    Several nodes are one ``TwinGroup``: on each SYNC ``before_step(plants)`` once, every
    plant stepped, the TPDOs sent in ascending COB-ID order. ``ready(twin, where)`` is
    called for each node; ``monitor`` watches the first.

    If the bus fails, every node's stats carry the one ``bus_lost`` line."""
    first = sessions[0]
    if first.bus.interface == "virtual":
        raise ConfigError("bus.interface: virtual reaches only this process; to serve a controller in "
                          "another process use socketcan (vcan0, tools/setup-vcan) or remote")
    for session in sessions:
        if session.motor.model != "rigid":
            raise ConfigError(f"motor.model: {session.motor.model} runs in-process only; the twin's CiA 402 "
                              f"profile carries a force command (0x6071), not a voltage")
    if len(sessions) > 1:
        check_shared_bus(sessions)
    check_bus_use(first)
    with ExitStack() as stack:
        bus = open_bus(first.bus)
        stack.callback(bus.shutdown)
        if frames:
            log = FrameLog(frames, first.bus, False, incomplete=incomplete)
            stack.callback(log.close)
        twins = [TwinNode(bus, s, clock=s.clock, eds_path=s.drive.eds or None) for s in sessions]
        for twin in twins:
            twin.on_notice = say
            if ready is not None:
                ready(twin, describe(first.bus))
        if monitor is not None:
            stack.enter_context(monitor(twins[0]))
        server = twins[0] if len(twins) == 1 and before_step is None else TwinGroup(twins, before_step=before_step)
        try:
            server.serve(stop, wall_clock_consumer=True)       # a process of its own: see TwinNode.serve
        except can.CanError as exc:
            out = []
            for twin in twins:
                stats = twin.stats()
                stats["bus_lost"] = bus_lost_text(first.bus, exc, f"after {stats['frames']['sync']} SYNC")
                out.append(stats)
            return out
        return [twin.stats() for twin in twins]


__all__ = ["run_over_bus", "run_axes_over_bus", "serve_drive", "serve_drives", "BusError", "BusLost"]
