"""Logging every frame on the bus in python-can's formats (.log candump, .asc, .blf, ...).

A separate listening bus on the same channel sees what a candump on the wire would see
(the in-process bus delivers each frame to every other bus on the channel).
In lockstep nothing is written during the run -- the frames wait in the listener's queue
and are written afterwards, so logging changes neither the loop's speed much nor its
results; in realtime a python-can Notifier thread writes them as they come.
"""

from __future__ import annotations

import can

from motor_twin.runtime.bus import BusError, open_bus


class FrameLog:
    def __init__(self, path: str, bus_cfg, lockstep: bool, timing=None):
        try:
            self._writer = can.Logger(path)
        except (ValueError, OSError) as exc:
            raise BusError(f"--frames {path}: {exc}") from None
        self.path = path
        self._bus = open_bus(bus_cfg, lockstep, timing)
        self._notifier = None if lockstep else can.Notifier(self._bus, [self._writer], 0.05)
        self.count = 0

    def close(self) -> int:
        if self._notifier is not None:
            self._notifier.stop(1.0)
        msg = self._bus.recv(0)
        while msg is not None:
            self._writer(msg)
            self.count += 1
            msg = self._bus.recv(0)
        self._writer.stop()
        self._bus.shutdown()
        return self.count
