"""Sessions over the CAN bus: the controller through the CiA 402 master, the twin node alone.

``run_over_bus``: ``drive.kind: twin`` puts the twin node in this process on the
configured bus next to the master (on ``virtual`` the master drives it synchronously: each
frame it sends is handled before the send returns -- deterministic and fast; on any other
interface the twin serves the bus from its own thread like a separate device);
``drive.kind: cia402`` talks to whatever drive answers on the bus.
``serve_drive``: the twin node alone, for a controller in another process or a
third-party master (``motor-twin drive``).
"""

from __future__ import annotations

import threading
from contextlib import ExitStack

import can

from drivers.base import DriveFault
from drivers.cia402.master import Cia402Drive
from drivers.cia402.pdo import default_maps
from drivers.cia402.profile import import_eds
from drivers.twin.node import TwinNode
from motor_twin.config import ConfigError
from motor_twin.runtime.bus import BusError, bus_error_text, check_bus_use, describe, open_bus
from motor_twin.runtime.clock import make_clock
from motor_twin.runtime.frames import FrameLog
from motor_twin.runtime.session import run_session
from motor_twin.runtime.timing import BusTiming


def check_bus_model(session) -> None:
    if session.motor.model != "rigid":
        raise ConfigError(f"motor.model: {session.motor.model} runs in-process only; the twin's CiA 402 "
                          f"profile carries a force command (0x6071), not a voltage")


def check_bus_budget(session, timing: BusTiming) -> float:
    """Bus time of one cycle (SYNC + enabled TPDOs + RPDO) in s; it must fit in the period."""
    od = import_eds(session.drive.eds, session.drive.node_id)
    dlcs = [0] + [m.dlc for kind in ("RPDO", "TPDO") for m in default_maps(od, kind) if m.enabled]
    busy_s = sum(timing.frame_time_s(n) for n in dlcs)
    if busy_s >= session.period_s:
        raise ConfigError(f"bus.bitrate: at {session.bus.bitrate} bit/s one cycle's frames take "
                          f"{busy_s * 1e6:.0f} us, more than the {session.period_s * 1e6:.0f} us period "
                          f"(rate_hz {session.rate_hz:g}); raise the bitrate or lower the rate")
    return busy_s


def run_over_bus(session, kind=None, frames: str | None = None, label=None, observers=(),
                 clock_method: str = "hybrid"):
    lockstep = session.clock == "lockstep"
    timing = BusTiming(session.bus.bitrate, session.bus.worst_case_stuffing)
    check_bus_use(session)
    check_bus_model(session)
    check_bus_budget(session, timing)
    with ExitStack() as stack:
        log = None
        master_bus = open_bus(session.bus, lockstep)
        stack.callback(master_bus.shutdown)
        if frames:
            log = FrameLog(frames, session.bus, lockstep)
            stack.callback(log.close)
        twin = peer = None
        if session.drive.kind == "twin":
            twin_bus = open_bus(session.bus, lockstep)
            stack.callback(twin_bus.shutdown)
            twin = TwinNode(twin_bus, session, frame_time_s=timing.frame_time_s)
            if session.bus.interface == "virtual":
                peer = twin
            else:
                stop = threading.Event()
                thread = threading.Thread(target=twin.serve, args=(stop,), daemon=True, name="twin-node")
                thread.start()
                stack.callback(thread.join, 2.0)
                stack.callback(stop.set)
        drive = Cia402Drive(master_bus, session, timing, peer=peer)
        try:
            return run_session(session, kind, drive=drive, plant=twin.plant if twin else None,
                               label=label, observers=observers,
                               clock=make_clock(session.clock, clock_method))
        except can.CanError as exc:
            raise BusError(bus_error_text(session.bus, exc)) from None


def serve_drive(session, stop: threading.Event, frames: str | None = None, ready=None,
                monitor=None) -> dict:
    """Run the twin node alone on the configured bus until ``stop`` is set; its stats.

    ``monitor(twin)``, if given, returns a context manager that watches the node while it
    serves (the Rerun drive monitor)."""
    if session.bus.interface == "virtual":
        raise ConfigError("bus.interface: virtual reaches only this process; to serve a controller in "
                          "another process use socketcan (vcan0, tools/setup-vcan) or remote")
    check_bus_use(session)
    timing = BusTiming(session.bus.bitrate, session.bus.worst_case_stuffing)
    check_bus_model(session)
    with ExitStack() as stack:
        bus = open_bus(session.bus, False)
        stack.callback(bus.shutdown)
        if frames:
            log = FrameLog(frames, session.bus, False)
            stack.callback(log.close)
        twin = TwinNode(bus, session, frame_time_s=timing.frame_time_s)
        if ready is not None:
            ready(twin, describe(session.bus))
        if monitor is not None:
            stack.enter_context(monitor(twin))
        try:
            twin.serve(stop)
        except can.CanError as exc:
            raise BusError(bus_error_text(session.bus, exc)) from None
        return twin.stats()


__all__ = ["run_over_bus", "serve_drive", "check_bus_budget", "DriveFault", "BusError"]
