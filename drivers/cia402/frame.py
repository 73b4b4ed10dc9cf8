"""A can.Message that python-can's virtual bus can copy cheaply.

The virtual bus deep-copies every frame for every receiver; ``can.Message.__deepcopy__``
goes through the checking constructor and a generic bytearray deepcopy (~5.7 us here,
three times per cycle). A cyclic frame only needs its fields and a fresh data buffer.
Other interfaces never copy, so the class changes nothing there.
"""

from __future__ import annotations

import can


class Frame(can.Message):
    __slots__ = ()

    def __init__(self, arbitration_id: int, dlc: int):
        super().__init__(arbitration_id=arbitration_id, data=bytearray(dlc), is_extended_id=False)

    def __deepcopy__(self, memo) -> can.Message:
        new = can.Message.__new__(can.Message)
        new.timestamp = self.timestamp
        new.arbitration_id = self.arbitration_id
        new.is_extended_id = False
        new.is_remote_frame = False
        new.is_error_frame = False
        new.channel = self.channel
        new.dlc = self.dlc
        new.data = bytearray(self.data)
        new.is_fd = False
        new.is_rx = True
        new.bitrate_switch = False
        new.error_state_indicator = False
        return new


def nonblocking_recv(bus):
    """``recv(0)`` for the lockstep path: a function returning the next frame or None.

    On python-can's VirtualBus it reads the bus's own receive queue (``bus.queue``) directly:
    the same frames in the same order, without BusABC.recv's filter and logging layers
    (no filters are set on these buses), about a microsecond less per frame. Any other bus
    goes through ``bus.recv(0)``.
    """
    q = getattr(bus, "queue", None)
    if q is None or not hasattr(q, "get_nowait"):
        return lambda: bus.recv(0)
    import queue as _queue

    get, empty = q.get_nowait, _queue.Empty

    def recv():
        try:
            return get()
        except empty:
            return None
    return recv
