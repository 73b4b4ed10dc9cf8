"""What the CiA 402 masters of several nodes on one bus share: one SYNC, one heartbeat, one stop.

One master process drives every node of a bus (as a CANopen network has one SYNC
producer and one NMT master): each node has its own :class:`~drivers.cia402.master.Cia402Drive`
(its own dictionary, mapping, protections, and its own handle on the bus), and they are
joined by one ``SharedCycle``:

- the first drive joined (the first axis) produces the SYNC and the master's heartbeat
  (0x700 + master.node_id); the others only take their own TPDOs after that SYNC and send
  their RPDOs, so a loop that calls ``read(t)`` on every drive in axis order, then ``write``
  on every drive in axis order, puts one SYNC per cycle on the bus and the RPDOs in axis
  order;
- cycle 0 starts after the configuration frames of every node (``t0_s``), not only the
  first one's;
- ``axes_stop``: a fault on one node quick-stops every axis (``all``: its ``read`` or
  ``write`` raises, the loop ends, and leaving the drives safe stops them together), or
  only its own (``own``: that drive quick-stops its axis in the cycles that follow and
  reports ``fault``; the other axes run on);
- leaving the drives safe (``disable`` of any of them) quick-stops every axis still
  cycling in the same cycles -- one SYNC for all -- until each is at rest.

A single drive has a ``SharedCycle`` of its own: the one-axis master is the case of one.
"""

from __future__ import annotations

import time

from drivers.protocol import profile as p
from drivers.protocol.frame import Frame

AXES_STOP = ("all", "own")


class SharedCycle:
    def __init__(self, axes_stop: str = "all", shared_rpdo: bool = False):
        """``shared_rpdo``: every axis's controlword and target force in one RPDO, on the COB-ID
        of the first node's RPDO1 (``pdo_plan.shared``), sent once all of them wrote their part."""
        if axes_stop not in AXES_STOP:
            raise ValueError(f"axes_stop: {axes_stop!r}; choose from {', '.join(AXES_STOP)}")
        self.axes_stop = axes_stop
        self.shared_rpdo = shared_rpdo
        self.shared_rpdo_cob: int | None = None
        self._parts: dict = {}           # drive -> its part of the shared RPDO this cycle
        self._let_go: list = []          # axes_stop own: drives the loop let go of, stopped here
        self.drives: list = []
        self.sync_wall_s = 0.0           # monotonic time of the latest SYNC (realtime deadlines)
        self.stopping = False
        self._opened_t_s = None          # the cycle whose SYNC is out

    def join(self, drive) -> None:
        self.drives.append(drive)
        ids = self.node_ids
        for d in self.drives:
            d._siblings = ids - {d.node_id}
        if self.shared_rpdo and len(self.drives) > 1:
            self.shared_rpdo_cob = p.RPDO1_BASE + self.drives[0].node_id

    @property
    def producer(self):
        """The drive whose bus carries the SYNC and the master's heartbeat: the first axis."""
        return self.drives[0]

    @property
    def node_ids(self) -> frozenset[int]:
        return frozenset(d.node_id for d in self.drives)

    def enabled(self) -> None:
        """A drive was enabled: cycle 0 of every drive starts at the first whole period after
        the configuration frames of all of them (each drive heard its own)."""
        self.stopping, self._opened_t_s = False, None      # a new run: its cycles count from 0
        self._let_go = []
        enabled = [d for d in self.drives if d._cyclic]
        t0_s = max(d.t0_s for d in enabled)
        for d in enabled:
            d.t0_s = t0_s

    def is_open(self, t_s: float) -> bool:
        """Whether the SYNC of cycle ``t_s`` is out."""
        return t_s == self._opened_t_s

    def open_cycle(self, t_s: float, now_s: float) -> None:
        """The heartbeat that is due and the SYNC of cycle ``t_s``, from the producer; every
        drive notes the cycle's time. The first call of a cycle sends them; later calls of
        the same cycle (the other axes' reads) find them sent. Before the SYNC, every drive's
        queue is emptied of what is not this cycle's (the caller emptied its own)."""
        if t_s == self._opened_t_s:
            return
        self._opened_t_s = t_s
        drives = self.drives
        for d in self._let_go:               # their quick stop goes on: the loop no longer writes them
            if d._cyclic and not self.stopping:
                d.send_rpdo(p.CW_QUICK_STOP, 0, d._position_inc)
        if len(drives) > 1:
            for d in drives:
                if d._cyclic:
                    d._drain(t_s)
        self.producer._send_cycle_opening(t_s, now_s)
        self.sync_wall_s = time.monotonic()
        for d in self.drives:
            d._last_t_s = t_s

    def share_rpdo(self, drive, data: bytes, stamp_s: float, fd: bool) -> None:
        """One axis's part of the shared RPDO (the whole frame, zeros in the other axes'
        bytes); once every cycling axis gave its part, the frame goes out on ``drive``'s bus."""
        parts = self._parts
        parts[drive] = data
        cycling = [d for d in self.drives if d._cyclic]
        if any(d not in parts for d in cycling):
            return
        frame = bytearray(len(data))
        for part in parts.values():
            for i, byte in enumerate(part):
                frame[i] |= byte
        parts.clear()
        drive.bus.send(Frame(self.shared_rpdo_cob, bytes(frame), stamp_s, fd))
        drive._bits += drive.timing.frame_bits(len(frame), fd)

    def let_go(self, drive) -> bool:
        """``drive.disable()`` with axes_stop own while other axes still run: from now on the
        cycle sends its quick stop each cycle and takes its TPDOs as they come; True then. False
        when it is the last running axis, or the axes stop together (its disable stops them all)."""
        if not self.own_stop() or self.stopping:
            return False
        running = [d for d in self.drives if d._cyclic and d is not drive and d not in self._let_go]
        if not running:
            return False
        if drive not in self._let_go:
            drive._out = True
            self._let_go.append(drive)
            drive._event("WARNING", f"{drive.node}: its axis stopped alone (axes_stop own), the others run on")
        return True

    def let_go_drives(self) -> list:
        return list(self._let_go)

    def own_stop(self) -> bool:
        """Whether a fault stops only the axis of the node that has it."""
        return self.axes_stop == "own" and len(self.drives) > 1

    def stop_all(self) -> None:
        """Every axis still cycling: quick stop while it moves, together, one SYNC per cycle,
        then shutdown with zero force (see ``Cia402Drive.disable``). Each drive's
        ``stopped_by`` says how its axis ended. Runs once; never raises."""
        if self.stopping:
            return
        self.stopping = True
        cyclic = [d for d in self.drives if d._cyclic]
        if not cyclic:
            return
        moving = []
        for d in cyclic:
            reason = d._at_rest_or_stopped()
            if reason is None:
                moving.append(d)
            else:
                d.stopped_by = reason
        try:
            self._quick_stop(cyclic, moving)
        except BaseException as exc:          # noqa: BLE001 - a second Ctrl-C: shut down at once
            for d in moving:
                if d.stopped_by is None:
                    d.stopped_by = f"quick stop cut short ({type(exc).__name__})"
        for d in cyclic:
            d._event("INFO", f"{d.node}: {d.stopped_by}; shutdown, zero force, NMT pre-operational")
        try:
            for d in cyclic:
                d.send_rpdo(p.CW_SHUTDOWN, 0, d._position_inc)
            producer = self.producer
            t_s = producer._last_t_s + producer.period_s       # the next cycle's SYNC carries it out
            producer.send_sync(producer.t0_s + t_s)
            for d in cyclic:
                if d._lockstep:                                  # its answer, so it is on the log too
                    d._take_tpdos(t_s, min(d.response_timeout_s, 1.0), time.monotonic)
        except Exception:       # noqa: BLE001 - leaving the drives safe must not mask the first error
            pass

    def _quick_stop(self, cyclic, moving) -> None:
        if not moving:
            return
        first = moving[0]
        period_s, lockstep = first.period_s, first._lockstep
        for d in moving:
            d._event("WARNING", f"{d.node}: quick stop at t = {d._last_t_s:.4f} s, the axis moving")
        t_s = max(d._last_t_s for d in cyclic)
        still = {d.node_id: 0 for d in moving}
        silent: set[int] = set()
        timeout_s = max(d.drive_cfg.stop_timeout_s for d in moving)
        for _ in range(max(1, round(timeout_s / period_s))):
            for d in cyclic:
                if d in moving:
                    d.send_rpdo(p.CW_QUICK_STOP, 0, d._position_inc)
                else:              # at rest or stopped already: zero force, its RPDO watchdog fed
                    d.send_rpdo(p.CW_SHUTDOWN, 0, d._position_inc)
            t_s += period_s
            if not lockstep:
                time.sleep(period_s)                   # pace the stop by the wall clock, roughly
            cyclic[0]._drain(t_s)                      # not this cycle's (see Cia402Drive.read)
            self.open_cycle(t_s, time.monotonic())
            for d in cyclic:
                if d not in moving:                    # its answer taken, so it is not left queued
                    if d.node_id not in silent and d._take_tpdos(t_s, d._tpdo_wait_s(),
                                                                 time.monotonic if d._lockstep else None):
                        silent.add(d.node_id)          # gone: not waited for again
                    continue
                done = d._quick_stop_cycle(t_s, still)
                if done is not None:
                    d.stopped_by = done
                    moving.remove(d)
            if not moving:
                return
        for d in moving:
            d.stopped_by = (f"quick stop did not bring the axis to rest within drive.stop_timeout_s "
                            f"{d.drive_cfg.stop_timeout_s:g} s")
