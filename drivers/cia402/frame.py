"""The cyclic frames (SYNC, RPDO, TPDO): ``can.Message`` values that are never changed once sent.

python-can's virtual bus deep-copies every frame for every receiver. For a general
``can.Message`` that goes through the checking constructor, a bytearray deepcopy and
``copy.deepcopy``'s memo bookkeeping (which raises and catches a KeyError on every call):
about a sixth of the instructions of a whole bus cycle here, three frames a cycle.

A ``Frame`` is built fresh for every send, its data is immutable ``bytes``, and nobody
changes it afterwards, so, like a tuple, it is its own deep copy: every receiver on the
channel gets the same object, to read. VirtualBus still stamps it on the way (timestamp,
channel, is_rx); those stamps are the same for every receiver of one send (no bus here
receives its own frames). A listener that wants to change a frame must build its own
``can.Message``. Other interfaces never copy, so nothing changes there.
"""

from __future__ import annotations

import can


class Frame(can.Message):
    __slots__ = ()

    def __init__(self, arbitration_id: int, data: bytes, timestamp: float = 0.0):
        # the fields can.Message's constructor would check and set, without the checks:
        # the cyclic path only builds frames from its own compiled PDO mappings
        self.timestamp = timestamp
        self.arbitration_id = arbitration_id
        self.is_extended_id = False
        self.is_remote_frame = False
        self.is_error_frame = False
        self.channel = None
        self.dlc = len(data)
        self.data = data              # bytes: a receiver cannot change what the others see
        self.is_fd = False
        self.is_rx = False
        self.bitrate_switch = False
        self.error_state_indicator = False

    def __deepcopy__(self, memo) -> "Frame":
        return self            # never changed once sent (see the module docstring)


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
