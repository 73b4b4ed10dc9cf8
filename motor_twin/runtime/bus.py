"""Opening the CAN bus from config: ``can.Bus(interface=..., channel=..., bitrate=...)``.

Any python-can interface works (virtual, socketcan for vcan0/can0, remote from
python-can-remote, vendor adapters). In lockstep the virtual bus keeps the timestamps the
timing model puts on the frames. A bus that cannot be opened raises :class:`BusError`
with one line saying which bus and why (e.g. errno 97: no CAN in this kernel).
"""

from __future__ import annotations

import can


class BusError(RuntimeError):
    """The configured bus cannot be opened or used; the message is one line."""


def check_bus_use(session) -> None:
    """What only matters when the session goes over a bus (not for ``--in-process``): the
    interface is one python-can knows, and lockstep has the twin on the virtual bus."""
    from motor_twin.config import ConfigError

    known = getattr(can.interfaces, "VALID_INTERFACES", None)
    if known and session.bus.interface not in known:
        raise ConfigError(f"bus.interface: {session.bus.interface!r} is not a python-can interface; "
                          f"choose from {', '.join(sorted(known))}")
    if session.clock == "lockstep" and (session.drive.kind != "twin" or session.bus.interface != "virtual"):
        raise ConfigError(f"clock: lockstep runs the twin in this process on the virtual bus; with "
                          f"drive.kind {session.drive.kind} on bus.interface {session.bus.interface} "
                          f"use clock: realtime")


def describe(bus_cfg) -> str:
    return f"{bus_cfg.interface}:{bus_cfg.channel}"


def open_bus(bus_cfg, lockstep: bool = False):
    kwargs = {"interface": bus_cfg.interface, "channel": bus_cfg.channel}
    if bus_cfg.interface == "virtual":
        kwargs["preserve_timestamps"] = lockstep
    else:
        kwargs["bitrate"] = bus_cfg.bitrate
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusError(bus_error_text(bus_cfg, exc)) from None
    if bus_cfg.interface == "virtual":
        _lighter_receive_queue(bus)
    return bus


def _lighter_receive_queue(bus) -> None:
    """Give a python-can VirtualBus a ``queue.SimpleQueue`` as its receive queue.

    VirtualBus keeps one unbounded ``queue.Queue`` per bus in its channel's list and calls
    only ``put(item, block, timeout)`` and ``get(block, timeout)`` on it; ``SimpleQueue``
    has exactly those, is just as thread-safe, and is written in C: a frame crosses the bus
    about 1.5 us sooner (3.3 -> 1.8 us per send + receive here), three frames a cycle.
    Every other listener on the channel keeps its own queue and sees the same frames.
    Precondition: no traffic on the channel while a bus is being opened (VirtualBus.send
    walks the channel's list without its lock, so a frame sent during the swap could land
    in the old queue). Sessions open every bus before the first frame. A bus without these
    attributes (another python-can version) keeps its own queue.
    """
    import queue

    from can.interfaces import virtual

    old, channel = getattr(bus, "queue", None), getattr(bus, "channel", None)
    lock = getattr(virtual, "channels_lock", None)
    if type(old) is not queue.Queue or old.maxsize != 0 or not isinstance(channel, list) or lock is None:
        return
    new = queue.SimpleQueue()
    with lock:
        channel[channel.index(old)] = new
        bus.queue = new


def bus_error_text(bus_cfg, exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    hint = ""
    if getattr(exc, "errno", None) == 97 or "Address family not supported" in text:
        hint = " -- this kernel has no CAN support (errno 97); use bus.interface virtual or remote"
    elif bus_cfg.interface == "socketcan":
        hint = f" -- is {bus_cfg.channel} up? (tools/setup-vcan creates vcan0)"
    return f"bus {describe(bus_cfg)}: cannot open: {text}{hint}"
