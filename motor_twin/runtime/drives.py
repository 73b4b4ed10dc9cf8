"""Drives built from their own config section, as python-can builds a bus from ``interface``.

``open_drive(session, stack)`` reads ``drive.kind`` and gives a :class:`DriveSetup`: the
drive the loop talks to, and the probe for the report -- what only a simulation can tell:
``true_parameters()`` now, and the drive side's own ``stats()``. There is no probe where
nobody can know them: a drive in another process, a real axis.

- in-process (``--in-process``, and the default of ``run_session``): the plant behind a
  ``DirectDrive``, no bus; its command is the plant's input (force, or voltage).
- ``twin``: the twin drive node on the configured bus beside the CiA 402 master. On the
  in-process bus (``virtual``) the node is attached to its bus and handles every frame as
  it is sent; on any other bus it serves from its own thread, like a separate device.
- ``cia402``: the master alone, against whatever CiA 402 drive answers on the bus.

Everything opened is closed by ``stack`` (an ``ExitStack``), in reverse order.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import can

from drivers.base import Drive
from drivers.bus_fanout import BusFanout
from drivers.cia402.master import Cia402Drive
from drivers.cia402.shared_cycle import SharedCycle
from drivers.direct import DirectDrive
from drivers.transport import InProcessBus
from drivers.twin.node import TwinNode
from drivers.twin.node_group import TwinGroup
from motor_twin.config import ConfigError
from motor_twin.plant.electrical import ElectricalMotor
from motor_twin.plant.motor import LinearMotor
from motor_twin.runtime.bus import check_bus_use, open_bus
from motor_twin.runtime.bus_budget import check_bus_budget, check_shared_rpdo
from motor_twin.runtime.frames import FrameLog
from motor_twin.runtime.timing import bus_timing

DRIVE_KINDS = ("twin", "cia402")


@dataclass
class DriveSetup:
    drive: Drive
    probe: object | None = None      # true_parameters() (and stats()), where a simulation knows them


def build_plant(session):
    """The twin of ``motor.model``: rigid (force input) or electrical (voltage input)."""
    cls = ElectricalMotor if session.motor.model == "electrical" else LinearMotor
    return cls(session.motor, session.encoder, session.period_s, session.seed)


def attach_twin(twin: TwinNode, bus, stack) -> None:
    """Put the twin node to work on ``bus``: handed every frame as it is sent on the
    in-process bus (at the frame's virtual time in lockstep, the monotonic clock in
    realtime), or served from a thread of its own on any other bus."""
    if isinstance(bus, InProcessBus):
        if bus.virtual_time:
            bus.deliver_to(twin.handle)
        else:
            handle, clock = twin.handle, time.monotonic
            bus.deliver_to(lambda msg: handle(msg, clock()))
        return
    stop = threading.Event()

    def serve():
        try:
            twin.serve(stop)
        except can.CanError:
            # The bus failed under the twin (interface down): the master's next send or recv
            # on the same interface fails too and ends the run in one line; a traceback from
            # this thread would only repeat it.
            pass

    thread = threading.Thread(target=serve, daemon=True, name="twin-node")
    thread.start()
    stack.callback(thread.join, 2.0)
    stack.callback(stop.set)


def open_drive(session, stack, *, in_process: bool = False, frames: str | None = None,
               frames_time: str = "virtual", incomplete=None) -> DriveSetup:
    """One axis: ``open_drives`` of one session."""
    return open_drives([session], stack, in_process=in_process, frames=frames, frames_time=frames_time,
                       incomplete=incomplete)[0]


def open_drives(sessions, stack, *, in_process: bool = False, frames: str | None = None,
                frames_time: str = "virtual", incomplete=None, axes_stop: str = "all",
                before_step=None) -> list[DriveSetup]:
    """One :class:`DriveSetup` per session (an axis), in their order, on one bus.

    The sessions share the ``bus`` section, the clock and the rate, and have distinct
    ``drive.node_id``s. Over a bus, one master drives every node through one handle on it
    (``BusFanout``: each drive reads every frame, and what they send leaves in send order),
    sharing one cycle (``SharedCycle``: one SYNC
    and one heartbeat per cycle, the first axis's drive sends them; ``axes_stop``: ``all``
    quick-stops every axis on a fault of one, ``own`` only its own). The twin nodes are served
    together (``TwinGroup``: ``before_step(plants)`` once per SYNC, the TPDOs in COB-ID order).
    The bus budget is checked for all the nodes together before anything is opened."""
    sessions = list(sessions)
    if not sessions:
        raise ValueError("open_drives: no session")
    if in_process:
        for session in sessions:
            if session.drive.kind != "twin":
                raise ConfigError("--in-process runs the twin plant without a bus; it cannot drive a cia402 drive")
        out = []
        for session in sessions:
            direct = DirectDrive(build_plant(session), session.period_s, watchdog_cycles=session.drive.watchdog_cycles)
            out.append(DriveSetup(direct, direct))
        return out
    for session in sessions:
        if session.drive.kind not in DRIVE_KINDS:
            raise ConfigError(f"drive.kind: {session.drive.kind!r}; choose from {', '.join(DRIVE_KINDS)}")
    check_shared_bus(sessions)
    first = sessions[0]
    lockstep = first.clock == "lockstep"
    timing = bus_timing(first.bus)
    check_bus_use(first)
    check_bus_budget(sessions)
    master_bus = open_bus(first.bus, lockstep, timing)
    stack.callback(master_bus.shutdown)
    # one handle for the one master: its drives' frames leave in the order they are sent
    if len(sessions) == 1:
        masters = [master_bus]
    else:
        fanout = BusFanout(master_bus)
        masters = [fanout.view() for _ in sessions]
        for view in masters:
            stack.callback(view.shutdown)
    if frames:
        log = FrameLog(frames, first.bus, lockstep, timing, frames_time, incomplete)
        stack.callback(log.close)
    twins = {}
    served = [s for s in sessions if s.drive.kind == "twin"]
    if served:
        twin_bus = open_bus(first.bus, lockstep, timing)
        stack.callback(twin_bus.shutdown)
        for session in served:
            twins[session.drive.node_id] = TwinNode(twin_bus, session, clock=session.clock,
                                                    eds_path=session.drive.eds or None)
        if len(twins) == 1 and before_step is None:
            attach_twin(next(iter(twins.values())), twin_bus, stack)
        else:
            attach_twin(TwinGroup(list(twins.values()), before_step=before_step), twin_bus, stack)
    cycle = SharedCycle(axes_stop, shared_rpdo=first.bus.shared_rpdo)
    return [DriveSetup(Cia402Drive(bus, session, timing, cycle=cycle), twins.get(session.drive.node_id))
            for bus, session in zip(masters, sessions)]


def check_shared_bus(sessions) -> None:
    """Several axes on one bus: one bus section, clock and rate, a node id each; a shared
    RPDO (bus.shared_rpdo) that fits the frame."""
    first = sessions[0]
    check_shared_rpdo(sessions)
    seen = {}
    for i, session in enumerate(sessions):
        node = session.drive.node_id
        if node in seen:
            raise ConfigError(f"drive.node_id: axes {seen[node] + 1} and {i + 1} both have node id {node}; "
                              f"each node on one bus needs its own (1-127)")
        seen[node] = i
        if node == first.master.node_id:
            raise ConfigError(f"drive.node_id: {node} of axis {i + 1} is the master's own (master.node_id)")
        for key in ("bus", "clock", "rate_hz"):  # (the bus section holds shared_rpdo and fd)
            if getattr(session, key) != getattr(first, key):
                raise ConfigError(f"{key}: axis {i + 1} differs from axis 1; the axes of one bus share "
                                  f"the bus section, the clock and the rate")
