"""The CiA 402 master: the Drive the control loop uses against ANY CiA 402 drive on a CAN bus.

configure(): object dictionary from the EDS, NMT pre-operational, then the drive's own
objects read and checked (``commissioning``: identity 0x1000/0x1018, modes 0x6502, rated
force 0x6076, position unit 0x60A8), settings written (mode 10 = cyclic synchronous
torque, cycle period 0x1006 / 0x60C2, max force 0x6072, position limits 0x607D,
following-error window 0x6065), protection written (the drive's heartbeat 0x1017, its
consumer of the master's heartbeat 0x1016, what it does when that stops 0x6007), and
the PDOs planned (``pdo_plan``: the drive's mapping kept, or one written for it).
enable(): NMT start, then the 402 state walk by SDO to operation enabled; a latched
fault is refused with its code unless the session asks to reset it.
read(t) / write(force): heartbeat, SYNC, TPDOs in, RPDOs out, every cycle; hand-encoded
with precompiled ``struct`` formats (canopen's PDO classes cost far more per frame than a
2 kHz cycle has, see ``tools/bench_bus.py``). The master checks the following error
itself, whatever the drive maps.
disable(), on every way out (the end of a run, a fault, Ctrl-C): an axis that is moving
is quick-stopped first (controlword 0x02, cycling on until it is at rest, at most
``drive.stop_timeout_s``), then "shutdown" with zero force and NMT pre-operational.

canopen serves the acyclic part (EDS parsing, SdoClient over RemoteNode, NMT) with its
notifier thread; the cyclic phase reads the bus itself. The master only sends and
receives frames: it runs the same code on the in-process bus, on vcan0 or on a real can0.
What differs is the ``clock``:

- ``lockstep``: after each SYNC the master waits for all the drive's TPDOs before it
  computes (up to ``response_timeout_s``, then one line naming the node). Virtual time:
  SYNC k is stamped t0 + k Ts, with t0 the first whole period after the configuration
  frames (on the in-process bus, the wire time of those frames).
- ``realtime``: it waits for the TPDOs until 90 % of the period has passed; a cycle
  without them is counted, and ``drive.watchdog_cycles`` such cycles in a row fault.

Several nodes on one bus: one master drive per node, joined by a ``SharedCycle``
(``drivers.cia402.shared_cycle``): one SYNC and one heartbeat per cycle for all, the first
read of a cycle sends them; each drive takes its own node's TPDOs and counts the other
nodes' frames as ``sibling``; leaving the drives safe stops every axis together.
"""

from __future__ import annotations

import logging
import math
import time

import can
import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from drivers.base import Drive, DriveFault, FrameKindRefused
from drivers.bus_capabilities import capabilities_of
from drivers.cia402 import commissioning as cm
from drivers.cia402 import pdo_plan
from drivers.cia402.heartbeat import HeartbeatThread
from drivers.cia402.shared_cycle import SharedCycle
from drivers.protocol import profile as p
from drivers.protocol.drive_objects import drive_objects
from drivers.protocol.eds import import_eds, twin_eds_path
from drivers.protocol.frame import Frame
from drivers.protocol.pdo import COB_DISABLED, picker
from motor_twin.plant.saturation import clamp

# canopen logs an SDO timeout (as an error) before raising it; the master turns the
# exception into one line of its own, so the library's copy would only be noise.
logging.getLogger("canopen").setLevel(logging.CRITICAL)

_MISSING_OBJECT = (0x06020000, 0x06090011)     # object / sub-index does not exist
# A drive whose mapping is fixed in firmware answers a mapping write with one of these,
# whatever its EDS says: read-only object, or value range of parameter exceeded.
_FIXED_MAPPING = (0x06010002, 0x06090030)
_K_SW, _K_POS, _K_TQ = (p.STATUSWORD, 0), (p.POSITION_ACTUAL, 0), (p.TORQUE_ACTUAL, 0)
_ABORT_OPTIONS = {"none": 0, "fault": 1, "disable_voltage": 2, "quick_stop": 3}     # 0x6007


class _LatestTimestamp(can.Listener):
    """The time of the latest frame the master received (the bus's time line)."""

    def __init__(self):
        self.latest_s = 0.0

    def on_message_received(self, msg) -> None:
        if msg.timestamp > self.latest_s:
            self.latest_s = msg.timestamp


class _Network(canopen.Network):
    """canopen's Network that, on a bus that delivers in ``send`` (the in-process bus), hands
    its listeners after each send the frames that have already arrived: there the answer comes
    before ``send`` returns, so an SDO exchange needs no hop through the notifier thread (tens
    of ms per session on this machine). On any other bus only the notifier thread reads: a
    second reader of a python-can-remote websocket hung both (one thread took half of the
    other's frame)."""

    def __init__(self, bus, listeners):
        super().__init__(bus)
        self.listeners = listeners
        self._drain = capabilities_of(bus).delivers_in_send
        self.malformed = 0               # SDO responses / EMCY not 8 bytes, dropped here

    def notify(self, can_id, data, timestamp):
        # CiA 301: an SDO response and an EMCY are 8 bytes. canopen unpacks them with struct
        # and would raise struct.error from a shorter one (a traceback mid-configuration, or
        # in the notifier thread); dropped and counted, the SDO then times out in one line.
        if (p.SDO_TX_BASE <= can_id < p.SDO_TX_BASE + 0x80 or p.EMCY_BASE < can_id < p.EMCY_BASE + 0x80) \
                and len(data) != 8:
            self.malformed += 1
            return
        super().notify(can_id, data, timestamp)

    def send_message(self, can_id, data, remote=False):
        super().send_message(can_id, data, remote)
        if not self._drain:
            return
        recv, listeners = self.bus.recv, self.listeners
        msg = recv(0)
        while msg is not None:
            for listener in listeners:
                listener.on_message_received(msg)
            msg = recv(0)


class _MappingRefused(DriveFault):
    """The drive refused a write of its PDO mapping as a fixed mapping refuses it."""

    def __init__(self, text: str, where: str, code: int):
        super().__init__(text)
        self.where, self.code = where, code


CLOCKS = ("lockstep", "realtime")


class Cia402Drive(Drive):
    name = "cia402"

    def __init__(self, bus, session, timing, *, clock: str | None = None, eds_path: str | None = None,
                 state_timeout_s: float = 1.0, wall_heartbeat: bool | None = None,
                 cycle: SharedCycle | None = None):
        """``cycle``: what this drive shares with the other nodes' drives on the same bus (one
        SYNC, one heartbeat, how a fault stops the axes: ``drivers.cia402.shared_cycle``);
        by default a cycle of its own."""
        d = session.drive
        clock = clock or session.clock
        if clock not in CLOCKS:
            raise ValueError(f"clock: {clock!r}; choose from {', '.join(CLOCKS)}")
        self.bus = bus
        self.clock = clock
        self._lockstep = clock == "lockstep"
        self.node_id = d.node_id
        self.node = f"node {d.node_id}"
        self.period_s = session.period_s
        self.resolution_m = session.encoder.resolution
        self.configured_rated_N = d.rated_force
        self.following_error_m = d.following_error_limit
        self.watchdog_cycles = d.watchdog_cycles
        self.response_timeout_s = d.response_timeout_s
        self.sdo_timeout_s = d.sdo_timeout_s
        self.sdo_retries = d.sdo_retries
        self.sdo_retried: list[str] = []     # the object of each request sent again (no answer came)
        self.drive_cfg = d
        self._session = session                # its settings become the drive's objects (configure)
        self.master_id = session.master.node_id
        self.heartbeat_s = session.master.heartbeat_ms * 1e-3
        self.timing = timing
        self.eds_path = eds_path or d.eds or twin_eds_path()
        self.state_timeout_s = state_timeout_s
        self.where = f"{session.bus.interface}:{session.bus.channel}"
        self.facts = cm.DriveFacts()
        self.plan = None
        self._network = None
        self._heard = _LatestTimestamp()
        self._cyclic = False
        self._fault: str | None = None
        self.stopped_by: str | None = None         # how the last disable() left the axis
        self.skipped_objects: list[str] = []
        # objects read by SDO once the axis is stopped at the end of a run (a temperature the
        # session records as a condition): "0xIIII:S" -> the value, or why it was not read
        self.read_at_end = tuple(a for a in (session.health.temperature_address,) if a is not None)
        self.objects_at_end: dict[str, int | str] = {}
        self.emcy_log: list[tuple[float, int, int]] = []
        self.counts = {"sync": 0, "tpdo": 0, "rpdo": 0, "emcy": 0, "heartbeat": 0, "heartbeat_out": 0,
                       "heartbeat_wall": 0, "unknown": 0, "late_tpdo": 0, "tpdo_missing": 0, "malformed": 0,
                       "foreign_sync": 0, "duplicate_tpdo": 0, "sibling": 0}
        self._malformed = None         # (COB-ID, length, mapped length) of the last bad-length TPDO
        self._bits = 0
        self._arrival_s = 0.0
        self._missing = 0              # consecutive cycles without all TPDOs
        self._last_t_s = 0.0           # the cycle time of the last SYNC
        self._next_heartbeat_t_s = 0.0
        # Whether the heartbeat also goes out by the wall clock. Not by default on a bus whose
        # time line is virtual (the in-process bus in lockstep): every node on it shares that
        # time line, so no consumer there runs on the wall clock, and a frame sent by the wall
        # clock would change the time line of a run that is frame-for-frame reproducible.
        self._wall_heartbeat = (not capabilities_of(bus).virtual_time if wall_heartbeat is None
                                else wall_heartbeat)
        self._siblings = frozenset()   # the other nodes of the cycle (SharedCycle.join)
        self._own_heartbeat = p.HEARTBEAT_BASE + self.master_id
        self._cycle = cycle if cycle is not None else SharedCycle()
        self._cycle.join(self)
        # the first node's drive sends the SYNC and the master's heartbeat for all of them
        self._producer = self._cycle.producer is self
        if not self._producer:
            self._wall_heartbeat = False
        self._out = False              # axes_stop own: faulted, its axis quick-stopped, the others run on
        self._gone = False             # ... and its TPDOs stopped coming: not waited for again
        self._fault_untold = False     # ... found in write, raised by the next read
        self._wall_due_s = math.inf    # monotonic time the next heartbeat is due by the wall clock
        self._heartbeat_thread = None  # the acyclic phase's (``drivers.cia402.heartbeat``)
        self._drive_heartbeat = None   # (monotonic time, NMT state) of the drive's last heartbeat
        self._position_inc = self._previous_inc = 0
        self.t0_s = 0.0                # time of cycle 0 on the bus's time line
        self.origin_inc = 0            # drive position at enable = controller's zero
        self._recorder = None          # the session's recorder, for loop-health channels/events
        self._load_buf = None          # per-cycle bus load, % (recorder channel)
        self._bits_at_sync = 0

    def attach_recorder(self, recorder) -> None:
        """Loop health for telemetry: bus load per cycle as a channel; state changes, faults
        and EMCY frames as text events (rare, so they may allocate)."""
        self._recorder = recorder
        self._load_buf = recorder.add_channel("bus_load_pct")

    def _event(self, level: str, text: str) -> None:
        if self._recorder is not None:
            self._recorder.event(level, text)

    # ------------------------------------------------------------------ acyclic: SDO / NMT

    def _sdo_var(self, index, sub):
        obj = self._node.sdo[index]          # (no hasattr(obj, "raw"): reading .raw is an upload)
        return obj if isinstance(obj, canopen.sdo.base.SdoVariable) else obj[sub]

    def _transfer(self, index: int, sub: int, transfer):
        """One SDO exchange; a request left unanswered for drive.sdo_timeout_s is sent again,
        up to drive.sdo_retries times, each one counted. Safe for every request the master
        sends: each is an expedited read, or an expedited write of a value, which a second
        copy leaves as the first did (a controlword of 0x80 resets a fault on the rising
        edge of bit 7, which a repeat does not make again). A write that acts each time it
        arrives (0x1010 store, 0x1011 restore, a program download) would not be; the master
        makes none."""
        for attempt in range(self.sdo_retries + 1):
            try:
                return transfer(self._sdo_var(index, sub))
            except SdoCommunicationError:
                if attempt == self.sdo_retries:
                    raise
                self.sdo_retried.append(f"0x{index:04X}:{sub}")

    def sdo_write(self, index: int, sub: int, value: int, optional: bool = False) -> None:
        """Write one object of the drive by SDO (``optional``: an object the drive does not
        have is noted and skipped); a refusal or silence is a DriveFault naming it."""
        try:
            self._transfer(index, sub, lambda var: setattr(var, "raw", value))
        except KeyError:                      # not in the EDS: the drive does not have it either
            if optional:
                self.skipped_objects.append(f"0x{index:04X}:{sub}")
                return
            raise DriveFault(f"{self.node}: {self.eds_path} has no object 0x{index:04X}:{sub}") from None
        except SdoAbortedError as exc:
            if optional and exc.code in _MISSING_OBJECT:
                self.skipped_objects.append(f"0x{index:04X}:{sub}")
                return
            text = f"{self.node} refused SDO write 0x{index:04X}:{sub} = {value}: {exc}"
            if exc.code in _FIXED_MAPPING and p.RPDO_COMM <= index < p.TPDO_MAP + 0x200:
                raise _MappingRefused(text, f"0x{index:04X}:{sub} = {value}", exc.code) from exc
            raise DriveFault(text) from exc
        except SdoCommunicationError as exc:
            raise self._no_answer(index, exc) from None

    def sdo_read(self, index: int, sub: int = 0, optional: bool = False) -> int | None:
        """Read one object of the drive by SDO (``optional``: None for an object it does not
        have); a refusal or silence is a DriveFault naming it."""
        try:
            return self._transfer(index, sub, lambda var: var.raw)
        except KeyError:
            if optional:
                return None
            raise DriveFault(f"{self.node}: {self.eds_path} has no object 0x{index:04X}:{sub}") from None
        except SdoAbortedError as exc:
            if optional and exc.code in _MISSING_OBJECT:
                return None
            raise DriveFault(f"{self.node} refused SDO read 0x{index:04X}:{sub}: {exc}") from None
        except SdoCommunicationError as exc:
            raise self._no_answer(index, exc) from None

    def _optional_read(self, index: int, sub: int = 0) -> int | None:
        return self.sdo_read(index, sub, optional=True)

    def _no_answer(self, index, exc) -> DriveFault:
        tries = self.sdo_retries + 1
        return DriveFault(f"{self.node} does not answer SDO 0x{index:04X} on {self.where} ({exc}; asked {tries} "
                          f"time{'s' if tries != 1 else ''}, {self.sdo_timeout_s:g} s each: drive.sdo_retries, "
                          f"drive.sdo_timeout_s); check that the drive is powered and that drive.node_id and "
                          f"bus.bitrate match it")

    def nmt(self, command: int) -> None:
        """Send an NMT command (CiA 301: 0x01 start, 0x02 stop, 0x80 pre-operational, ...) to the drive."""
        self._network.send_message(p.NMT_COB, bytes([command, self.node_id]))

    def connect(self) -> None:
        """Object dictionary from the EDS and canopen's network on the bus (SDO and NMT); no
        frame yet. ``configure`` starts with it; ``motor-twin check --drive`` needs only this."""
        if self._network is not None:
            return
        self._od = import_eds(self.eds_path, self.node_id)
        self._network = _Network(self.bus, [])
        self._network.listeners += [canopen.network.MessageListener(self._network), self._heard]
        # a short read timeout: stopping the notifier at enable() waits for its current read
        self._network.notifier = can.Notifier(self.bus, self._network.listeners, 0.002)
        self._node = canopen.RemoteNode(self.node_id, self._od)
        # the master asks again itself (_transfer), counting it; canopen's client asks once
        self._node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
        self._node.sdo.MAX_RETRIES = 1
        self._network.add_node(self._node)

    def inspect(self) -> None:
        """Read and check what the drive is (identity, modes, force and position scaling) and
        plan its PDOs; nothing is written to the drive. A mismatch is a DriveFault."""
        self.connect()
        read, facts = self._optional_read, self.facts
        cm.check_identity(read, self._od, self.node, self.eds_path, facts)
        cm.check_modes(read, self.node, facts)
        cm.check_rated_force(read, self.configured_rated_N, self.node, facts)
        cm.check_scaling(read, self.resolution_m, self.node, facts)
        self.plan = self._plan_pdos()

    def _plan_pdos(self):
        od, cfg = self._od, self.drive_cfg
        read_only = pdo_plan.mapping_is_read_only(od, "TPDO") or pdo_plan.mapping_is_read_only(od, "RPDO")
        try:
            if self._cycle.shared_rpdo_cob is not None and (cfg.pdo == "keep" or read_only):
                raise pdo_plan.PlanError("several axes' targets in one RPDO (bus.shared_rpdo) need the drive's "
                                         "mapping written, and it is kept (drive.pdo: keep, or read-only in its EDS)")
            if cfg.pdo == "keep" or read_only:
                note = "the EDS marks the PDO mapping read-only: kept as it is" if read_only and cfg.pdo != "keep" else ""
                return pdo_plan.check(pdo_plan.read_from_drive(self._pdo_read, od, "RPDO"),
                                      pdo_plan.read_from_drive(self._pdo_read, od, "TPDO"), "keep", note)
            return pdo_plan.check(self._rpdo_write_maps(), pdo_plan.packed(od, "TPDO"), "write")
        except pdo_plan.PlanError as exc:
            raise DriveFault(f"{self.node}: {exc}") from None

    def _rpdo_write_maps(self):
        """The RPDO mapping written to the drive: the master's objects packed into its own
        RPDOs, or, with bus.shared_rpdo, its part of the RPDO every axis of the cycle shares."""
        cob_id = self._cycle.shared_rpdo_cob
        if cob_id is None:
            return pdo_plan.packed(self._od, "RPDO")
        drives = self._cycle.drives
        return pdo_plan.shared(self._od, drives.index(self), len(drives), cob_id)

    def _pdo_read(self, index: int, sub: int) -> int:
        return self.sdo_read(index, sub)

    def configure(self) -> None:
        self.connect()
        self.nmt(p.NMT_PREOP)
        self.inspect()
        given = drive_objects(self._session, rated_force_N=self.facts.rated_force_N)
        self.sdo_write(p.MODES_OF_OPERATION, 0, p.MODE_CST)
        period_us = round(given[(p.CYCLE_PERIOD, 0)])
        self.sdo_write(p.CYCLE_PERIOD, 0, period_us, optional=True)
        value, exponent = _interpolation_period(period_us)
        self.sdo_write(p.INTERPOLATION_PERIOD, 1, value, optional=True)
        self.sdo_write(p.INTERPOLATION_PERIOD, 2, exponent, optional=True)
        self._max_permille = min(32767, round(given[(p.MAX_TORQUE, 0)]))
        self.sdo_write(p.MAX_TORQUE, 0, min(65535, self._max_permille), optional=True)
        for key in ((p.SOFTWARE_POSITION_LIMIT, 1), (p.SOFTWARE_POSITION_LIMIT, 2), (p.FOLLOWING_ERROR_WINDOW, 0)):
            self.sdo_write(*key, round(given[key]), optional=True)
        self._protect()
        if self.plan.mode == "write":
            try:
                for m in self._rpdo_write_maps() + pdo_plan.packed(self._od, "TPDO"):
                    self._write_mapping(m)
            except _MappingRefused as refused:
                self.plan = self._plan_fixed(refused)
        self._compile()
        if self._pdo_fd:
            self._check_fd_frames()

    def _check_fd_frames(self) -> None:
        """bus.fd: the first RPDO goes out in its CAN FD frame while the drive is still
        pre-operational, where CiA 301 has it take no PDO (and its content is controlword 0,
        zero force, should one take it), so a bus that cannot carry FD frames refuses here,
        in one line, before anything is enabled -- not with the axis enabled mid-run."""
        cob_id, st, pick = self._rpdos[0]
        if cob_id == self._cycle.shared_rpdo_cob:
            # the shared RPDO's nodes before this one may be enabled already: the frame goes on this
            # node's own RPDO1 COB-ID instead, which no node takes (the first node's is the shared one,
            # sent while every other node is still pre-operational)
            cob_id = p.RPDO1_BASE + self.node_id
        try:
            self.bus.send(Frame(cob_id, st.pack(*pick((0, 0, 0, 0))), 0.0, True))
        except can.CanError as exc:
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise FrameKindRefused(
                f"bus {self.where} refused a CAN FD frame (bus.fd: true): {text}; the interface and the "
                f"drive must take CAN FD (vcan: ip link set DEV mtu 72; a CAN adapter: ip link set DEV "
                f"type can bitrate B dbitrate D fd on), or set bus.fd: false") from None

    def _protect(self) -> None:
        """The drive watches the master (0x1016, 0x6007) and the master the drive (0x1017).
        A drive without a heartbeat consumer is noted: losing the master is then guarded
        only by its SYNC/RPDO watchdogs, if it has those. The master's heartbeat goes out by
        the wall clock from here on (``drivers.cia402.heartbeat``), once the drive knows whose
        it is (a heartbeat a drive does not watch is a frame it counts as ignored)."""
        d = self.drive_cfg
        if d.heartbeat_ms:
            self.sdo_write(p.HEARTBEAT_TIME, 0, d.heartbeat_ms, optional=True)
        self.drive_heartbeat_s = (self._optional_read(p.HEARTBEAT_TIME) or 0) * 1e-3
        if d.heartbeat_timeout_ms:
            before = len(self.skipped_objects)
            self.sdo_write(p.HEARTBEAT_CONSUMER, 1, self.master_id << 16 | d.heartbeat_timeout_ms, optional=True)
            self.sdo_write(p.ABORT_CONNECTION, 0, _ABORT_OPTIONS[d.abort_connection], optional=True)
            if len(self.skipped_objects) > before:
                self.facts.notes.append("the drive has no heartbeat consumer 0x1016 or no 0x6007: it will not "
                                        "stop by itself if the master dies")
                self._event("WARNING", f"{self.node}: {self.facts.notes[-1]}")
        if self._wall_heartbeat and self._heartbeat_thread is None:
            self._heartbeat_thread = HeartbeatThread(self.bus, self._network.send_lock, self.master_id,
                                                     self.heartbeat_s)
            self._heartbeat_thread.start()

    def _write_mapping(self, m) -> None:
        """CiA 301 mapping procedure: disable, clear, fill, set count, set type, enable. A
        drive that refuses it as a fixed mapping does (_MappingRefused) gets this PDO's
        COB-ID back as it was, so its own mapping runs as before."""
        cob_before = self.sdo_read(m.comm_index, 1)
        self.sdo_write(m.comm_index, 1, m.cob_id | COB_DISABLED)
        try:
            if not m.enabled:
                return
            self.sdo_write(m.map_index, 0, 0)
            for i, e in enumerate(m.entries, 1):
                self.sdo_write(m.map_index, i, e.word)
            self.sdo_write(m.map_index, 0, len(m.entries))
            self.sdo_write(m.comm_index, 2, m.transmission)
            self.sdo_write(m.comm_index, 1, m.cob_id)
        except _MappingRefused:
            try:
                self.sdo_write(m.comm_index, 1, cob_before)
            except _MappingRefused:
                pass                  # left disabled: the mapping read back shows it
            raise

    def _plan_fixed(self, refused: _MappingRefused):
        """The drive refused its mapping as a fixed one does (its EDS said nothing of it):
        its mapping, read back, is used as with drive.pdo: keep when it carries what the
        master needs; else the refusal names what is missing."""
        fixed = (f"the drive refused the mapping write {refused.where} (SDO abort 0x{refused.code:08X}), "
                 f"so its mapping is fixed")
        note = f"{fixed}; its own mapping carries what the master needs: kept, as with drive.pdo: keep"
        try:
            plan = pdo_plan.check(pdo_plan.read_from_drive(self._pdo_read, self._od, "RPDO"),
                                  pdo_plan.read_from_drive(self._pdo_read, self._od, "TPDO"), "keep", note,
                                  fixed=fixed)
        except pdo_plan.PlanError as exc:
            raise DriveFault(f"{self.node}: {exc}") from None
        self.facts.notes.append(note)
        self._event("WARNING", f"{self.node}: {note}")
        return plan

    def _compile(self) -> None:
        """The cyclic path: one precompiled struct and slot picker per PDO."""
        rpdos, tpdos = self.plan.rpdos, self.plan.tpdos
        self._rpdos = tuple((m.cob_id, m.struct(), picker(tuple(pdo_plan.RPDO_SLOTS[e.index] for e in m.entries)))
                            for m in rpdos)
        fd = self._pdo_fd = self.timing.fd          # bus.fd: the PDOs go in CAN FD frames
        self._tpdo_slots = {m.cob_id: (m.struct(), m.keys, self.timing.frame_bits(m.dlc, fd), m.dlc) for m in tpdos}
        self._n_tpdo = len(tpdos)
        self._values = {k: 0 for m in tpdos for k in m.keys}
        t = self.timing
        self._bits_sync = t.frame_bits(0)
        self._bits_rpdo = sum(t.frame_bits(m.dlc, fd) for m in rpdos if m.cob_id != self._cycle.shared_rpdo_cob)
        self._bits_heartbeat = t.frame_bits(1)
        self.cycle_bus_time_s = t.frame_time_s(0) + sum(t.frame_time_s(m.dlc, fd) for m in rpdos + tpdos)
        rated_N = self.facts.rated_force_N
        self._permille_per_N = 1000.0 / rated_N
        self._N_per_permille = rated_N * 1e-3
        self._cob_emcy = p.EMCY_BASE + self.node_id
        self._cob_heartbeat = p.HEARTBEAT_BASE + self.node_id
        self._own_heartbeat = p.HEARTBEAT_BASE + self.master_id
        self._load_per_bit = 100.0 / (self.timing.bitrate * self.period_s)

    def enable(self) -> None:
        self.nmt(p.NMT_START)
        self.sdo_write(p.TARGET_TORQUE, 0, 0)
        sw = self.sdo_read(p.STATUSWORD)
        state = p.state_of(sw)
        if state in (p.FAULT, p.FAULT_REACTION_ACTIVE):
            code = self._optional_read(p.ERROR_CODE)
            what = f"EMCY 0x{code:04X} {p.emcy_text(code)} (0x603F)" if code is not None else "no error code 0x603F"
            if not self.drive_cfg.reset_fault:
                raise self._set_fault(f"{self.node} is in a latched fault: {what}; find its cause, then run "
                                      f"with --reset-fault (drive.reset_fault: true) to reset it")
            self._event("WARNING", f"{self.node}: resetting the latched fault {what} (drive.reset_fault)")
            self.sdo_write(p.CONTROLWORD, 0, 0)
            self.sdo_write(p.CONTROLWORD, 0, p.CW_FAULT_RESET)      # rising edge of bit 7
            self._wait_state(p.SWITCH_ON_DISABLED)
        elif state not in (p.SWITCH_ON_DISABLED, p.READY_TO_SWITCH_ON):
            self.sdo_write(p.CONTROLWORD, 0, p.CW_DISABLE_VOLTAGE)
            self._wait_state(p.SWITCH_ON_DISABLED)
        for cw, want in ((p.CW_SHUTDOWN, p.READY_TO_SWITCH_ON), (p.CW_SWITCH_ON, p.SWITCHED_ON),
                         (p.CW_ENABLE_OPERATION, p.OPERATION_ENABLED)):
            self.sdo_write(p.CONTROLWORD, 0, cw)
            self._wait_state(want)
        # The position at enable is the origin of the controller's coordinates (the trajectory
        # starts there); the drive's own limits stay absolute.
        self.origin_inc = self._position_inc = self._previous_inc = self.sdo_read(p.POSITION_ACTUAL)
        self._stop_notifier()                   # the cyclic phase reads the bus itself
        self._drain(0.0)
        self._bits = 0                          # bus load counts the cyclic phase only
        # cycle 0 starts at the first whole period after the configuration frames
        self.t0_s = math.ceil(self._heard.latest_s / self.period_s + 1e-9) * self.period_s
        self._cyclic = True
        self._cycle.enabled()
        self._bits_at_sync = 0
        self._next_heartbeat_t_s = 0.0
        self._event("INFO", f"{self.node} on {self.where}: operation enabled, "
                            f"cyclic synchronous torque at {1.0 / self.period_s:g} Hz")

    def _wait_state(self, want: str) -> None:
        deadline = time.monotonic() + self.state_timeout_s
        while True:
            sw = self.sdo_read(p.STATUSWORD)
            if p.state_of(sw) == want:
                return
            if time.monotonic() > deadline:
                raise DriveFault(f"{self.node} did not reach '{want}' within {self.state_timeout_s:g} s "
                                 f"(statusword 0x{sw:04X}: {p.state_of(sw)})")
            time.sleep(0.002)

    def close(self) -> None:
        """Stop listening (canopen's notifier thread) and heartbeating; sends nothing to the drive."""
        self._stop_heartbeat_thread()
        self._stop_notifier()

    def _stop_heartbeat_thread(self) -> None:
        if self._heartbeat_thread is not None:
            self._take_over_heartbeat()
        self._wall_due_s = math.inf             # the master says goodbye (NMT) or is gone

    def _stop_notifier(self) -> None:
        if self._network is not None and self._network.notifier is not None:
            self._network.notifier.stop(1.0)
            self._network.notifier = None

    def _drain(self, t_s: float) -> None:
        """Whatever waits on the bus (EMCY, heartbeat, a late TPDO), taken before the SYNC."""
        recv = self.bus.recv
        msg = recv(0)
        while msg is not None:
            self._other(msg, t_s)
            msg = recv(0)

    # ------------------------------------------------------------------ cyclic

    def _other(self, msg, t_s: float) -> None:
        """A frame that is not an expected TPDO: EMCY, heartbeat, a late TPDO, or unknown."""
        cid = msg.arbitration_id
        if self._siblings and not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id) \
                and self._of_sibling(cid, msg):
            self.counts["sibling"] += 1      # another node's traffic, or the shared SYNC and heartbeat
            return
        self._bits += self.timing.frame_bits(msg.dlc, msg.is_fd)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counts["unknown"] += 1
        elif cid == p.SYNC_COB:           # the master is the SYNC producer: any other is foreign
            self.counts["foreign_sync"] += 1
        elif cid == self._cob_emcy:
            self.counts["emcy"] += 1
            data = bytes(msg.data) + bytes(8)
            code, register = data[0] | data[1] << 8, data[2]
            self.emcy_log.append((t_s, code, register))
            self._event("ERROR", f"EMCY 0x{code:04X} from {self.node} at t = {t_s:.4f} s: "
                                 f"{p.emcy_text(code)} (error register 0x{register:02X})")
        elif cid == self._cob_heartbeat:
            self.counts["heartbeat"] += 1
            self._drive_heartbeat = (time.monotonic(), msg.data[0] if msg.dlc else None)
        elif cid in self._tpdo_slots and self._out:
            # axes_stop own, this axis stopping: its TPDOs come whenever, read as they come
            slot = self._tpdo_slots[cid]
            if msg.dlc == slot[3]:
                self._values.update(zip(slot[1], slot[0].unpack_from(msg.data)))
                self._previous_inc, self._position_inc = self._position_inc, self._values[_K_POS]
                self.counts["tpdo"] += 1
            else:
                self.counts["malformed"] += 1
        elif cid in self._tpdo_slots:
            # lockstep: the drive answered a SYNC that was not ours (a second producer); realtime:
            # it may also be our last cycle's, come too late. Either way not this cycle's.
            if msg.dlc != self._tpdo_slots[cid][3]:
                self.counts["malformed"] += 1
            else:
                self.counts["duplicate_tpdo" if self._lockstep else "late_tpdo"] += 1
        else:
            self.counts["unknown"] += 1

    def _of_sibling(self, cid: int, msg) -> bool:
        """A frame this drive's handle on the bus sees because several nodes share it: to or
        from another node of the cycle (its PDOs, SDO, EMCY, heartbeat, an NMT command for it),
        or the SYNC and heartbeat another drive of the cycle sent for all."""
        if cid == p.SYNC_COB or cid == self._own_heartbeat:
            return not self._producer
        if cid == p.NMT_COB:
            return msg.dlc == 2 and msg.data[1] in self._siblings
        return cid > p.SYNC_COB and (cid & 0x7F) in self._siblings

    def _tpdo_wait_s(self) -> float:
        """How long this cycle's TPDOs are waited for: lockstep, drive.response_timeout_s; in
        realtime until 90 % of the period after the SYNC (the same deadline for every node)."""
        if self._lockstep:
            return self.response_timeout_s
        return max(0.0, self._cycle.sync_wall_s + 0.9 * self.period_s - time.monotonic())

    def read(self, t_s: float) -> tuple[float, float]:
        if self._out:
            if self._fault_untold:           # a fault found in write: the loop hears of it here
                self._fault_untold = False
                raise DriveFault(self._fault)
            return self._read_stopped(t_s)
        try:
            return self._read(t_s)
        except DriveFault:
            if self._cycle.own_stop():
                self._leave_cycle_alone()
            raise

    def _leave_cycle_alone(self) -> None:
        """axes_stop own: this node faulted; from now on its axis is quick-stopped (by
        ``write`` while the loop still calls it, else by the cycle once ``disable`` let it go)
        and its drive waits for no TPDO that does not come, while the other axes run on."""
        self._out = True
        self._gone = self._missing > 0 or self._lockstep and self.counts["tpdo"] == 0
        self._event("WARNING", f"{self.node}: quick stop of its own axis (axes_stop own): {self._fault}")

    def _position_now(self) -> tuple[float, float]:
        return ((self._position_inc - self.origin_inc) * self.resolution_m,
                self._values.get(_K_TQ, 0) * self._N_per_permille)

    def _read_stopped(self, t_s: float) -> tuple[float, float]:
        """A node out of the run (axes_stop own): the cycle goes on for the others; its TPDOs
        are taken while they come, never raised on."""
        if not self._cycle.is_open(t_s):
            self._drain(t_s)
        self._cycle.open_cycle(t_s, time.monotonic() if self._wall_heartbeat else 0.0)
        if not self._gone:
            if self._take_tpdos(t_s, self._tpdo_wait_s(), time.monotonic if self._lockstep else None):
                self._gone = True
            else:
                self._previous_inc, self._position_inc = self._position_inc, self._values[_K_POS]
        return self._position_now()

    def _read(self, t_s: float) -> tuple[float, float]:
        lockstep = self._lockstep
        if self._heartbeat_thread is not None:
            self._take_over_heartbeat()
        # What waits before our SYNC is not this cycle's: a TPDO that came too late for its
        # cycle, or, in lockstep, the drive's answer to a foreign SYNC (taken as ours, it
        # would leave every later cycle one behind). Once another axis's read sent the SYNC,
        # this drive's queue was drained then (SharedCycle.open_cycle), and its TPDOs wait there.
        if not self._cycle.is_open(t_s):
            self._drain(t_s)
        if self._load_buf is not None:    # row k shows the bus time of cycle k-1's frames
            self._load_buf[self._recorder.slot] = (self._bits - self._bits_at_sync) * self._load_per_bit
            self._bits_at_sync = self._bits
        self._open_cycle(t_s, time.monotonic() if self._wall_heartbeat else 0.0)   # (0: never due)
        if lockstep:                           # the drive's time stands still until it answers
            missing = self._take_tpdos(t_s, self.response_timeout_s, time.monotonic)
        else:                                  # a drive on a real clock: until 90 % of the period
            missing = self._take_tpdos(t_s, self._tpdo_wait_s(), None)
        values = self._values
        if missing:
            if lockstep:
                raise self._set_fault(f"{self.node} sent {self._n_tpdo - missing} of its {self._n_tpdo} TPDOs "
                                      f"within {self.response_timeout_s:g} s of the SYNC at t = {t_s:.4f} s on "
                                      f"{self.where}: {self._silence()}")
            self.counts["tpdo_missing"] += 1
            self._missing += 1
            if self._missing >= self.watchdog_cycles:
                raise self._set_fault(f"no TPDO from {self.node} for {self._missing} cycles (t = {t_s:.4f} s) "
                                      f"on {self.where}: {self._silence()}")
        else:
            self._missing = 0
            sw = values[_K_SW]
            if sw & 0x6F != 0x27:                  # not "operation enabled"
                raise self._set_fault(self._state_text(sw, t_s))
        self._previous_inc, self._position_inc = self._position_inc, values[_K_POS]
        return ((self._position_inc - self.origin_inc) * self.resolution_m,
                values[_K_TQ] * self._N_per_permille)

    def _open_cycle(self, t_s: float, now_s: float) -> None:
        """The SYNC of cycle ``t_s`` and the heartbeat before it, once for every node of the
        cycle (``SharedCycle.open_cycle``)."""
        self._cycle.open_cycle(t_s, now_s)

    def _send_cycle_opening(self, t_s: float, now_s: float) -> None:
        """The heartbeat that is due (by session time, else by the wall clock ``now_s``), then
        the SYNC that opens cycle ``t_s``: the same order in the loop and in the quick stop."""
        if t_s >= self._next_heartbeat_t_s - 1e-9:
            self._send_heartbeat(t_s, now_s)
        elif now_s >= self._wall_due_s:
            self._send_wall_heartbeat(t_s, now_s)
        self.send_sync(self.t0_s + t_s)

    def _send_heartbeat(self, t_s: float, now_s: float) -> None:
        """The master's heartbeat (CiA 301: its NMT state, operational), every master.heartbeat_ms
        of cycle time: the drive's consumer (0x1016) takes its silence for a dead master. A
        consumer that counts SYNCs (a lockstep drive) is then served whatever the wall clock
        does; one on the wall clock is served by ``_send_wall_heartbeat`` as well."""
        self.bus.send(Frame(self._own_heartbeat, b"\x05", self.t0_s + t_s))
        self._bits += self._bits_heartbeat
        self.counts["heartbeat_out"] += 1
        # on the grid of heartbeat periods (no drift from cycle rounding); after a stall, from now
        self._next_heartbeat_t_s = max(self._next_heartbeat_t_s + self.heartbeat_s, t_s)
        if self._wall_heartbeat:
            self._wall_due_s = now_s + self.heartbeat_s

    def _send_wall_heartbeat(self, t_s: float, now_s: float) -> None:
        """A heartbeat because master.heartbeat_ms of wall time passed since the last one
        (CiA 301 times the consumer in real time): a drive slower than real time in lockstep,
        or a wait for its TPDOs. Counted apart (``heartbeat_wall``), so the cycle-time ones
        stay the same run after run; it does not move their grid."""
        self.bus.send(Frame(self._own_heartbeat, b"\x05", self.t0_s + t_s))
        self._bits += self._bits_heartbeat
        self.counts["heartbeat_wall"] += 1
        self._wall_due_s = now_s + self.heartbeat_s

    def _take_over_heartbeat(self) -> None:
        """The first cycle: the loop sends the heartbeat from now on, not the acyclic thread."""
        thread, self._heartbeat_thread = self._heartbeat_thread, None
        thread.stop()
        self.counts["heartbeat_wall"] += thread.sent
        if thread.last_s is not None:
            self._wall_due_s = thread.last_s + self.heartbeat_s

    def _silence(self) -> str:
        """Why a drive may have gone quiet: a TPDO of the wrong length, or from its heartbeat:
        gone, another NMT state, or a bus stall."""
        self._drain(self._last_t_s)
        if self._malformed is not None:
            cob, dlc, want = self._malformed
            return (f"a TPDO 0x{cob:03X} came with {dlc} bytes where its mapping has {want} "
                    f"(counted as malformed): the drive's mapping changed, or another node sends on its COB-ID")
        hb = self._drive_heartbeat
        if not self.drive_heartbeat_s:
            return "the drive sends no heartbeat (0x1017 = 0), so whether it is still there is unknown"
        if hb is None:
            return "it never sent a heartbeat either: is it powered and on this bus?"
        age_s = time.monotonic() - hb[0]
        if age_s > 3 * self.drive_heartbeat_s:
            return (f"it stopped heartbeating too (the last {age_s:.2f} s ago, 0x1017 = "
                    f"{self.drive_heartbeat_s * 1e3:g} ms): the drive is off or disconnected")
        if hb[1] != p.NMT_OPERATIONAL:
            return (f"its heartbeat says NMT {p.NMT_NAMES.get(hb[1], hex(hb[1] or 0))}: the drive left NMT "
                    f"operational, so it sends no PDOs")
        return "its heartbeat still comes and says operational: a bus stall or a PDO mapping that changed"

    def _take_tpdos(self, t_s: float, wait_s: float, lazy) -> int:
        """Unpack this cycle's TPDOs as they arrive, waiting at most ``wait_s`` in all;
        how many are missing. Any other frame goes to ``_other``. With ``lazy`` (the clock
        to read) the wait starts only when the bus is first found empty -- on the
        in-process bus the TPDOs are already there and no clock is read at all."""
        need = self._n_tpdo
        slots, values, recv = self._tpdo_slots, self._values, self.bus.recv
        heart = self._cycle.producer         # whose heartbeat every node's consumer watches
        deadline = None if lazy else time.monotonic() + wait_s
        while need:
            msg = recv(0)
            if msg is None:
                if deadline is None:
                    deadline = lazy() + wait_s
                now_s = time.monotonic()
                if now_s >= heart._wall_due_s:       # a long wait: the drives still hear the master
                    heart._send_wall_heartbeat(t_s, now_s)
                remaining = deadline - now_s
                if remaining <= 0:
                    break
                msg = recv(min(remaining, heart._wall_due_s - now_s))
                if msg is None:
                    continue
            slot = slots.get(msg.arbitration_id)
            if slot is None or msg.dlc != slot[3] or msg.is_remote_frame or msg.is_extended_id or \
                    msg.is_error_frame:
                if slot is not None and msg.dlc != slot[3] and not (
                        msg.is_remote_frame or msg.is_extended_id or msg.is_error_frame):
                    # a TPDO of the wrong length: its values cannot be read; the cycle waits on
                    # for the right one and, without it, fails naming this one
                    self.counts["malformed"] += 1
                    self._bits += self.timing.frame_bits(msg.dlc, msg.is_fd)
                    self._malformed = (msg.arbitration_id, msg.dlc, slot[3])
                    continue
                self._other(msg, t_s)
                continue
            st, keys, bits, _ = slot
            values.update(zip(keys, st.unpack_from(msg.data)))
            self._bits += bits
            self._arrival_s = msg.timestamp
            self.counts["tpdo"] += 1
            need -= 1
        return need

    def write(self, command: float, demand_m: float | None = None) -> None:
        if self._out:                             # axes_stop own: this axis is being stopped
            self.send_rpdo(p.CW_QUICK_STOP, 0, self._position_inc)
            return
        try:
            self._write(command, demand_m)
        except DriveFault:
            if not self._cycle.own_stop():
                raise
            self._leave_cycle_alone()
            self._fault_untold = True
            self.send_rpdo(p.CW_QUICK_STOP, 0, self._position_inc)

    def _write(self, command: float, demand_m: float | None) -> None:
        q = clamp(round(command * self._permille_per_N), self._max_permille)
        if demand_m is None:
            pos = self._position_inc
        else:
            pos = round(demand_m / self.resolution_m) + self.origin_inc
            error_m = (self._position_inc - pos) * self.resolution_m
            if error_m > self.following_error_m or -error_m > self.following_error_m:
                # the master's own following-error check: it holds whatever the drive maps
                raise self._set_fault(f"following error at t = {self._last_t_s:.4f} s: position "
                                      f"{error_m * 1e3:+.3f} mm off the demand, more than "
                                      f"drive.following_error_limit {self.following_error_m * 1e3:g} mm")
        self.send_rpdo(p.CW_ENABLE_OPERATION, q, pos)

    def send_rpdo(self, controlword: int, target_permille: int, demand_inc: int) -> None:
        """The command RPDOs as mapped, stamped right after the last TPDO."""
        values = (controlword, target_permille, demand_inc, 0)
        send, stamp, fd, shared = self.bus.send, self._arrival_s, self._pdo_fd, self._cycle.shared_rpdo_cob
        for cob_id, st, pick in self._rpdos:
            if cob_id == shared:          # this axis's part; the frame leaves with the last axis's
                self._cycle.share_rpdo(self, st.pack(*pick(values)), stamp, fd)
            else:
                send(Frame(cob_id, st.pack(*pick(values)), stamp, fd))
        self._bits += self._bits_rpdo
        self.counts["rpdo"] += 1

    def send_sync(self, timestamp_s: float) -> None:
        """A SYNC frame, stamped with the time it is due (the bus's time line in lockstep)."""
        self.bus.send(Frame(p.SYNC_COB, b"", timestamp_s))
        self._bits += self._bits_sync
        self.counts["sync"] += 1

    def _state_text(self, sw: int, t_s: float) -> str:
        state = p.state_of(sw)
        text = f"{self.node} left operation enabled at t = {t_s:.4f} s: {state} (statusword 0x{sw:04X})"
        self._drain(t_s)
        if self.emcy_log:
            _, code, _ = self.emcy_log[-1]
            text += f", EMCY 0x{code:04X} {p.emcy_text(code)}"
        return text

    def _set_fault(self, text: str) -> DriveFault:
        self._fault = text
        self._event("CRITICAL", text)
        return DriveFault(text)

    # ------------------------------------------------------------------ leaving the drive safe

    def _at_rest_or_stopped(self) -> str | None:
        """Why this axis needs no quick stop (its drive not enabled, or the axis at rest), or
        None when it moves."""
        state = p.state_of(self._values.get(_K_SW, 0))
        if state != p.OPERATION_ENABLED:
            return f"drive already {state}"
        if abs(self._position_inc - self._previous_inc) <= 1:
            return "at rest"
        return None

    def _quick_stop_cycle(self, t_s: float, still: dict) -> str | None:
        """One cycle of the quick stop (controlword 0x02 sent, the SYNC out): this node's TPDOs
        taken; how the stop ended, in words, once the drive reports the axis at rest -- switch
        on disabled after its stop (0x605A 1-3), or quick stop active with the position still
        for 5 cycles (``still`` counts them per node) -- or None while it goes on."""
        if self._take_tpdos(t_s, self._tpdo_wait_s(), time.monotonic if self._lockstep else None):
            if self._lockstep:      # a lockstep drive that does not answer is gone or stopped by itself
                return (f"quick stop, then no TPDO within drive.response_timeout_s "
                        f"{self.response_timeout_s:g} s at t = {t_s:.4f} s: {self._silence()}")
            return None
        self._previous_inc, self._position_inc = self._position_inc, self._values[_K_POS]
        state = p.state_of(self._values[_K_SW])
        if state not in (p.OPERATION_ENABLED, p.QUICK_STOP_ACTIVE):
            return f"quick stop, then {state} at t = {t_s:.4f} s"
        n = self.node_id
        still[n] = still[n] + 1 if abs(self._position_inc - self._previous_inc) <= 1 else 0
        if state == p.QUICK_STOP_ACTIVE and still[n] >= 5:
            return f"quick stop, at rest at t = {t_s:.4f} s"
        return None

    def disable(self) -> None:
        """Leave the drive safe, whatever happened: quick stop if the axis moves, then zero
        force, shutdown, NMT pre-operational. Never raises (the drive may be gone).

        Several nodes: every axis still cycling is stopped with this one, under one SYNC --
        except with axes_stop own while other axes run on: then the cycle quick-stops this axis
        in the cycles that follow (``SharedCycle.let_go``), and the last axis's ``disable``
        leaves them all safe."""
        cycle = self._cycle
        if self._cyclic and cycle.let_go(self):
            return
        try:
            if self._cyclic:          # every axis of the cycle, together (SharedCycle.stop_all)
                cycle.stop_all()
        except Exception:       # noqa: BLE001
            pass
        self._finish()
        for d in cycle.let_go_drives():
            if d is not self:
                d._finish()

    def _finish(self) -> None:
        """After the stop: the objects read at the end, NMT pre-operational, stop listening."""
        try:
            if self._network is not None:
                self._read_objects_at_end()
                self.nmt(p.NMT_PREOP)
        except Exception:       # noqa: BLE001 - leaving the drive safe must not mask the first error
            pass
        finally:
            self._cyclic = False
            self.close()
            if self._network is not None:
                try:
                    self._drain(self._last_t_s)
                except Exception:   # noqa: BLE001
                    pass

    def _read_objects_at_end(self) -> None:
        """``read_at_end`` by SDO, the axis at rest: canopen's notifier listens again for the
        answers (the cyclic phase read the bus itself). An object the EDS does not describe
        is uploaded as it is and read as a signed little-endian integer; a refusal or silence
        is kept as text, never raised (the drive is left safe first)."""
        if not self.read_at_end:
            return
        if self._network.notifier is None:
            self._network.notifier = can.Notifier(self.bus, self._network.listeners, 0.002)
        for index, sub in self.read_at_end:
            key = f"0x{index:04X}:{sub}"
            try:
                if index in self._od:
                    value = self.sdo_read(index, sub, optional=True)
                else:
                    data = self._node.sdo.upload(index, sub)
                    value = int.from_bytes(data, "little", signed=True) if 1 <= len(data) <= 8 else None
                self.objects_at_end[key] = value if value is not None else "the drive has no such object"
            except SdoAbortedError as exc:
                self.objects_at_end[key] = ("the drive has no such object" if exc.code in _MISSING_OBJECT
                                            else f"refused: {exc}")
            except (DriveFault, SdoCommunicationError) as exc:
                self.objects_at_end[key] = f"no answer: {exc}"
            except Exception as exc:     # noqa: BLE001 - a value not understood must not undo the safe stop
                self.objects_at_end[key] = f"not read: {type(exc).__name__}: {exc}"

    @property
    def fault(self) -> str | None:
        return self._fault

    def stats(self) -> dict:
        if self._network is not None and self._network.malformed:     # acyclic frames of the wrong length
            self.counts["malformed"] += self._network.malformed
            self._network.malformed = 0
        # the shutdown cycle included; the SYNCs counted where they were sent (the first node's drive)
        elapsed_s = self._cycle.producer.counts["sync"] * self.period_s
        load = 100.0 * self._bits / (self.timing.bitrate * elapsed_s) if elapsed_s else 0.0
        out = {"kind": "cia402", "clock": self.clock, "bus": self.where, "bitrate": self.timing.bitrate,
               "worst_case_stuffing": self.timing.worst_case, "node_id": self.node_id,
               "fd": self.timing.fd, "data_bitrate": self.timing.data_bitrate,
               "bus_load_pct": load, "cycle_bus_time_us": getattr(self, "cycle_bus_time_s", 0.0) * 1e6,
               "pdo_path": "hand-encoded (struct)", "frames": dict(self.counts),
               "emcy": [{"t_s": t, "code": f"0x{c:04X}", "text": p.emcy_text(c)} for t, c, _ in self.emcy_log],
               "drive": self.facts.as_dict(), "stopped": self.stopped_by}
        if self._siblings:
            # several nodes: bus_load_pct is this node's share (its PDOs, its drive's heartbeat
            # and EMCY; the SYNC and the master's heartbeat in the share of the node that sends them)
            out["shared_bus"] = {"nodes": sorted(self._cycle.node_ids), "sync_producer": self._producer,
                                 "sibling_frames": self.counts["sibling"]}
        if self.plan is not None:
            out["pdo"] = {"mode": self.plan.mode, "note": self.plan.note,
                          "rpdo": {m.name: [f"0x{e.index:04X}" for e in m.entries] for m in self.plan.rpdos},
                          "tpdo": {m.name: [f"0x{e.index:04X}" for e in m.entries] for m in self.plan.tpdos}}
        if self.skipped_objects:
            out["objects_not_on_drive"] = self.skipped_objects
        if self.objects_at_end:
            out["objects_at_end"] = dict(self.objects_at_end)
        out["sdo"] = {"timeout_s": self.sdo_timeout_s, "retries": len(self.sdo_retried),
                      "retried": list(self.sdo_retried)}
        warning = self.bus_warning()
        if warning:
            out["warning"] = warning
        return out

    def bus_warning(self) -> str | None:
        """One line for the end of a run when the bus carried frames this master did not
        expect (they were counted and not used): a second SYNC producer, the drive's answers
        to it, frames of unknown kind or COB-ID."""
        c = self.counts
        seen = [f"{c[k]} {what}" for k, what in (("foreign_sync", "foreign SYNC"), ("duplicate_tpdo", "duplicate TPDO"),
                                                ("unknown", "unknown"), ("malformed", "malformed")) if c[k]]
        if not seen:
            return None
        return (f"{self.node} on {self.where}: the bus carried frames that were not this cycle's: "
                f"{', '.join(seen)} (counted, not used; drive.frames in the report)")

def _interpolation_period(period_us: int) -> tuple[int, int]:
    """0x60C2: value (UNSIGNED8) * 10**index s; the finest index that fits."""
    for exponent in range(-6, 1):
        scale = 10 ** (exponent + 6)
        if period_us % scale == 0 and period_us // scale <= 255:
            return period_us // scale, exponent
    return min(255, round(period_us * 1e-3)), -3
