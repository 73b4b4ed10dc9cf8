"""The master's heartbeat while it is not cycling: a thread that sends it by the wall clock.

CiA 301 times a heartbeat consumer in real time, so a drive that watches the master (0x1016)
must hear it every ``master.heartbeat_ms`` of wall time whatever the master is doing. In the
cyclic phase the master's own loop sends it (one clock read per cycle, and a wait for a late
TPDO wakes up for it), so no second thread sends beside the SYNCs and RPDOs. Before that --
while it writes the drive's objects and walks the 402 states, each SDO answer waited for
inside canopen, and from ``enable()`` until its first cycle (the session still setting up) --
this thread sends it, under canopen's own send lock, the one every acyclic frame of the
master goes through.
"""

from __future__ import annotations

import threading
import time

import can

from drivers.protocol import profile as p


class HeartbeatThread:
    """Sends the master's heartbeat (0x700 + ``node_id``, NMT operational) every ``period_s``
    of wall time from ``start()`` until ``stop()``."""

    def __init__(self, bus, lock, node_id: int, period_s: float):
        self._bus, self._lock = bus, lock
        self._cob = p.HEARTBEAT_BASE + node_id
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0
        self.last_s: float | None = None        # monotonic time of its last heartbeat

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="cia402-heartbeat", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """No heartbeat from this thread once it returns."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _run(self) -> None:
        period, stop, clock = self._period_s, self._stop, time.monotonic
        due = clock()
        while not stop.is_set():
            frame = can.Message(arbitration_id=self._cob, data=b"\x05", is_extended_id=False)
            try:
                with self._lock:
                    if stop.is_set():              # the cyclic phase took over meanwhile
                        return
                    self._bus.send(frame)
            except Exception:          # noqa: BLE001 - a bus that fails: the master's next SDO names it
                return
            now = clock()
            self.sent += 1
            self.last_s = now
            # on the grid of periods; after a stall (a descheduled process) from now on
            due = max(due + period, now)
            stop.wait(due - now)
