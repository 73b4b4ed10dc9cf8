"""One bus handle shared by the masters of several nodes: one send order, every frame to each.

A master process drives several nodes through one CAN controller: what its drives send goes
out in the order they send it (the RPDOs of cycle k all before the SYNC of cycle k+1), and
each drive reads every frame the bus brings. Separate handles on one bus would not keep the
first promise everywhere: over ``bus.interface: tcp`` each handle is a connection of its own,
and the hub may read a later SYNC on one before an earlier RPDO on another.

``BusFanout(bus).view()`` gives each drive a python-can bus of its own to read: a frame read
from ``bus`` (by whichever view needs one) is put in every view's queue; a send goes straight
to ``bus``. A view declares the capabilities of ``bus`` (``drivers.bus_capabilities``): on the
in-process bus the answers are still there once ``send`` returns.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import can

from drivers.bus_capabilities import capabilities_of

# the longest one view holds the shared read while it waits for a frame: the others wait on it
_SLICE_S = 0.002


class BusFanout:
    def __init__(self, bus):
        self.bus = bus
        self._views: list[BusView] = []
        self._reading = threading.Lock()

    def view(self) -> "BusView":
        view = BusView(self)
        self._views.append(view)
        return view

    def pump(self, timeout_s: float) -> None:
        """Read one frame from the bus (waiting at most ``timeout_s``) into every view's queue."""
        with self._reading:
            msg = self.bus.recv(timeout_s)
            if msg is not None:
                for view in self._views:
                    view._inbox.append(msg)


class BusView(can.BusABC):
    """One drive's handle on the shared bus; see the module docstring."""

    def __init__(self, fanout: BusFanout):
        bus = fanout.bus
        self._fanout = fanout
        self._inbox: deque = deque()
        self.capabilities = capabilities_of(bus)
        self._can_protocol = bus.protocol          # what the shared bus carries (CAN FD or not)
        self.channel_info = f"{bus.channel_info} (shared)"
        super().__init__(channel=bus.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._fanout.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        inbox = self._inbox
        if inbox:
            return inbox.popleft()
        if timeout == 0:
            self._fanout.pump(0)
            return inbox.popleft() if inbox else None
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = _SLICE_S if deadline is None else min(_SLICE_S, deadline - time.monotonic())
            if remaining <= 0:
                return inbox.popleft() if inbox else None
            self._fanout.pump(remaining)
            if inbox:
                return inbox.popleft()

    def _recv_internal(self, timeout: float | None):
        return self.recv(timeout), False

    def shutdown(self) -> None:
        """The shared bus stays open: whoever opened it closes it."""
        super().shutdown()
