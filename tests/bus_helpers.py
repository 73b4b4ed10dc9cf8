"""Helpers for the bus tests: a master and a twin on a private in-process channel."""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
from contextlib import contextmanager

import can

from drivers.cia402.master import Cia402Drive
from drivers.twin.node import TwinNode
from motor_twin.config import load_session
from motor_twin.runtime.bus import open_bus
from motor_twin.runtime.timing import bus_timing

_ids = itertools.count()


@contextmanager
def frames_heard_on_vcan0():
    """Every frame a listener on the kernel's vcan0 (CAN FD) hears while the block runs, in
    the order heard (what candump would show); the listener stops when the block ends."""
    sniffer = can.Bus(interface="socketcan", channel="vcan0", fd=True)
    seen: list[can.Message] = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            msg = sniffer.recv(0.05)
            if msg is not None:
                seen.append(msg)

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    try:
        yield seen
    finally:
        stop.set()
        thread.join(5)
        sniffer.shutdown()


def channel() -> str:
    return f"test_{os.getpid()}_{next(_ids)}"


class Pair:
    """Master + twin node + a listening bus (what candump would see), on the in-process bus.

    ``lockstep=True``: virtual time, the twin handles each frame at its wire time.
    ``lockstep=False``: a realtime twin whose clock is ``pair.now_s``, set by the test
    (the twin reads it when a frame arrives), so realtime behaviour is tested without
    depending on the wall clock."""

    def __init__(self, *overrides, enable=True, lockstep=True, drive=None, drive_eds=None, node_class=TwinNode):
        """``drive``: the drive side's own settings (its motor, encoder, node id), when it is
        not the twin of the master's session; ``drive_eds``: its dictionary; ``node_class``:
        the drive's code (a TwinNode that behaves as some real drive does)."""
        self.channel = channel()
        clock = "lockstep" if lockstep else "realtime"
        common = [f"bus.channel={self.channel}", f"clock={clock}"]
        self.session = load_session(None, [*common, *overrides])
        drive_session = self.session if drive is None else load_session(None, [*common, *drive])
        self.timing = bus_timing(self.session.bus)
        self.sniffer = open_bus(self.session.bus, lockstep, self.timing)
        self.master_bus = open_bus(self.session.bus, lockstep, self.timing)
        self.twin_bus = open_bus(self.session.bus, lockstep, self.timing)
        self.twin = node_class(self.twin_bus, drive_session, clock=clock, eds_path=drive_eds)
        self.now_s = 0.0
        if lockstep:
            self.twin_bus.deliver_to(self.twin.handle)
        else:
            self.twin_bus.deliver_to(lambda msg: self.twin.handle(msg, self.now_s))
        # the master's heartbeat by cycle time only: the realtime twin's clock here is the test's
        self.master = Cia402Drive(self.master_bus, self.session, self.timing, wall_heartbeat=False)
        if enable:
            self.master.configure()
            self.master.enable()
            self.frames()                     # forget the configuration phase

    @property
    def ts(self) -> float:
        return self.session.period_s

    def cycle(self, k: int, force_N: float, demand_m: float | None = None) -> tuple[float, float]:
        """Cycle k of the loop: SYNC (the twin's clock at k periods), TPDOs, the command."""
        self.now_s = k * self.ts
        x, f = self.master.read(k * self.ts)
        self.master.write(force_N, demand_m)
        return x, f

    def frames(self) -> list[can.Message]:
        out = []
        msg = self.sniffer.recv(0)
        while msg is not None:
            out.append(msg)
            msg = self.sniffer.recv(0)
        return out

    def close(self):
        self.master.disable()                 # stops its notifier thread, if configure() started one
        for bus in (self.sniffer, self.master_bus, self.twin_bus):
            bus.shutdown()


def tcp_channel() -> str:
    """HOST:PORT of a free loopback port, for ``bus.interface: tcp``."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{s.getsockname()[1]}"


def start_tcp_drive(ch: str, *args: str) -> subprocess.Popen:
    """``motor-twin drive --clock lockstep`` serving on the tcp bus ``ch`` (the hub), started
    and past its first line; ``args``: more of its flags. The caller stops it."""
    drive = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", "--clock", "lockstep", *args,
                              "--set", "bus.interface=tcp", "--set", f"bus.channel={ch}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = []
    reader = threading.Thread(target=lambda: line.append(drive.stdout.readline()), daemon=True)
    reader.start()
    reader.join(60)
    if not (line and line[0].startswith("twin drive node 1 on tcp:")):
        drive.kill()
        raise AssertionError(f"the drive did not start: {line}, exit {drive.poll()}")
    return drive


def node_sessions(node_ids, *overrides, channel_name=None, **replace_drive):
    """Copies of the default session, one per node id, on one private channel (the axes of
    one bus); ``replace_drive`` maps a node id to its own drive settings (a dict)."""
    import dataclasses

    base = load_session(None, [f"bus.channel={channel_name or channel()}", *overrides])
    out = []
    for node in node_ids:
        extra = replace_drive.get(f"node{node}", {})
        out.append(dataclasses.replace(base, drive=dataclasses.replace(base.drive, node_id=node, **extra)))
    return out


def run_axes(setups, sessions, cycles=None, before_cycle=None, axes_stop="all"):
    """The multi-axis loop of one bus, as the session loop runs it: per cycle ``read`` on every
    drive in axis order, every command computed, then ``write`` on every drive in axis order.
    Per axis the (position, applied force, command) of each cycle; the DriveFault that ended
    the run, or None. Every drive is left safe (``with``) whatever happened. ``before_cycle(k)``,
    if given, is called before each cycle's reads (a test's event at a known cycle). With
    ``axes_stop`` own, as motor_twin.runtime.axes does: an axis whose read raises is left
    (``disable``) and the others run on; the DriveFault is kept, not raised."""
    from contextlib import ExitStack

    from drivers.base import DriveFault
    from motor_twin.control.registry import build_controller
    from motor_twin.control.trajectory import default_trajectory, session_cycles

    ctrls = [build_controller(s, default_trajectory(s), None) for s in sessions]
    n = cycles or session_cycles(sessions[0], default_trajectory(sessions[0]))
    ts = sessions[0].period_s
    traces = [[] for _ in sessions]
    fault = None
    live, left, states = [True] * len(sessions), [None] * len(sessions), [(0.0, 0.0)] * len(sessions)
    try:
        with ExitStack() as stack:
            drives = [stack.enter_context(s.drive) for s in setups]
            for k in range(n):
                if before_cycle is not None:
                    before_cycle(k)
                t = k * ts
                for j, d in enumerate(drives):
                    if live[j]:
                        try:
                            states[j] = d.read(t)
                        except DriveFault as exc:
                            if axes_stop != "own":
                                raise
                            live[j], left[j] = False, exc
                            d.disable()
                commands = [c.step(t, x, f) for c, (x, f) in zip(ctrls, states)]
                for j, (d, u, c) in enumerate(zip(drives, commands, ctrls)):
                    if live[j]:
                        d.write(u, c.track.xd)
                for j, (trace, (x, f), u) in enumerate(zip(traces, states, commands)):
                    if live[j]:
                        trace.append((x, f, u))
    except DriveFault as exc:
        fault = exc
    if axes_stop == "own":
        return traces, fault, left
    return traces, fault
