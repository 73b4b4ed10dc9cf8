"""Helpers for the bus tests: a master and a twin on a private virtual channel, in lockstep."""

from __future__ import annotations

import itertools
import os

import can

from drivers.cia402.master import Cia402Drive
from drivers.twin.node import TwinNode
from motor_twin.config import load_session
from motor_twin.runtime.bus import open_bus
from motor_twin.runtime.timing import BusTiming

_ids = itertools.count()


def channel() -> str:
    return f"test_{os.getpid()}_{next(_ids)}"


class Pair:
    """Master + twin node + a listening bus (what candump would see), lockstep virtual bus."""

    def __init__(self, *overrides, enable=True, lockstep=True):
        self.channel = channel()
        self.session = load_session(None, [f"bus.channel={self.channel}", *overrides])
        self.timing = BusTiming(self.session.bus.bitrate, self.session.bus.worst_case_stuffing)
        self.sniffer = open_bus(self.session.bus, lockstep=lockstep)
        self.master_bus = open_bus(self.session.bus, lockstep=lockstep)
        self.twin_bus = open_bus(self.session.bus, lockstep=lockstep)
        self.twin = TwinNode(self.twin_bus, self.session, frame_time_s=self.timing.frame_time_s)
        self.master = Cia402Drive(self.master_bus, self.session, self.timing, peer=self.twin)
        if enable:
            self.master.configure()
            self.master.enable()
            self.frames()                     # forget the configuration phase

    @property
    def ts(self) -> float:
        return self.session.period_s

    def frames(self) -> list[can.Message]:
        out = []
        msg = self.sniffer.recv(0)
        while msg is not None:
            out.append(msg)
            msg = self.sniffer.recv(0)
        return out

    def close(self):
        for bus in (self.sniffer, self.master_bus, self.twin_bus):
            bus.shutdown()
