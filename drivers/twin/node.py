"""The twin drive node: CiA 402 slave firmware wrapped around the linear-motor plant.

What a master sees on the bus (node id N, CiA 301 predefined connection set):

- NMT (COB 0x000): boot-up (0x700+N, [0]) at start, pre-operational / operational /
  stopped, reset node / communication; heartbeat 0x700+N every 0x1017 ms.
- SDO server (0x600+N -> 0x580+N) over the object dictionary of ``motor_twin.eds``
  (canopen's LocalNode/SdoServer does the protocol; live objects are served from here).
- CiA 402 state machine (0x6040 / 0x6041), cyclic synchronous torque mode (10).
- On SYNC (0x080), in NMT operational: advance the plant by one cycle period (0x1006) with
  the force that became active at the previous SYNC (the drive's cycle is SYNC-driven, so
  plant time does not depend on frame jitter; a SYNC the master skipped is time the plant
  does not see), sample the encoder, run the protections,
  apply the RPDO received since the previous SYNC (synchronous RPDO: it takes effect at
  this SYNC, so a command written after SYNC k-1 drives the plant from SYNC k on -- the
  timing of ``drivers.direct.DirectDrive``), then send the TPDOs.
- Protections (fault reaction: force to zero at once, EMCY 0x80+N, statusword fault):
  RPDO missing for 0x2000 SYNC cycles, SYNC missing for as long (checked by ``tick``),
  following error (0x6065, against 0x607A when it is mapped), position limits (0x607D),
  target force above 0x6072. Fault reset: rising edge of controlword bit 7.
- Bad frames never raise: unknown COB-IDs are counted; an RPDO of the wrong length gets
  EMCY 0x8210, an SDO request that is not 8 bytes gets an SDO abort; all counted.

Time: the node's "now" is given with each frame (``handle(msg, now_s)``): in lockstep the
frame's virtual timestamp, when serving a real bus the local monotonic clock. Outgoing
frames are stamped with the end of their transmission (``frame_time_s``).
"""

from __future__ import annotations

import math
import struct
import threading
import time

import canopen
import can
from canopen.sdo import SdoAbortedError

from drivers.cia402 import profile as p
from drivers.cia402.frame import Frame, nonblocking_recv
from drivers.cia402.pdo import MappingError, entry_from_word, picker, read_map
from drivers.twin.sdo_block import SdoBlockServer, writable_in
from drivers.twin.state_machine import next_state
from motor_twin.plant.motor import LinearMotor

# object-dictionary keys (index, subindex) of the live objects
K_CW = (p.CONTROLWORD, 0)
K_SW = (p.STATUSWORD, 0)
K_POS = (p.POSITION_ACTUAL, 0)
K_VEL = (p.VELOCITY_ACTUAL, 0)
K_TQ = (p.TORQUE_ACTUAL, 0)
K_TARGET = (p.TARGET_TORQUE, 0)
K_OFFSET = (p.TORQUE_OFFSET, 0)
K_RATED = (p.RATED_TORQUE, 0)
K_MAX = (p.MAX_TORQUE, 0)
K_TPOS = (p.TARGET_POSITION, 0)
K_FEW = (p.FOLLOWING_ERROR_WINDOW, 0)
K_WD = (p.WATCHDOG_CYCLES, 0)
K_MODE = (p.MODES_OF_OPERATION, 0)
K_PERIOD = (p.CYCLE_PERIOD, 0)
K_HB = (p.HEARTBEAT_TIME, 0)
K_ERR = (p.ERROR_CODE, 0)
K_ERRREG = (p.ERROR_REGISTER, 0)
K_MODED = (p.MODES_DISPLAY, 0)
K_PMIN, K_PMAX = (p.SOFTWARE_POSITION_LIMIT, 1), (p.SOFTWARE_POSITION_LIMIT, 2)

# what an RPDO carries each cycle; anything else it maps is a setting (see _compile_pdos)
_RPDO_COMMANDS = (K_CW, K_TARGET, K_OFFSET, K_TPOS)
_ABORT_GENERAL = 0x08000000
_ABORT_RANGE = 0x06090030
_ABORT_TOO_LOW = 0x06090032
_ABORT_STATE = 0x08000022        # data cannot be stored because of the present device state


def _int_range(bits: int, signed: bool):
    return (-(1 << bits - 1), (1 << bits - 1) - 1) if signed else (0, (1 << bits) - 1)


class _PeriodicStub:
    """canopen's NmtSlave wants a periodic heartbeat task; the node sends heartbeats itself."""

    def stop(self):
        pass

    def update(self, data):
        pass


class _NodeNetwork(canopen.Network):
    """canopen Network whose sends are stamped and counted by the node (no notifier thread)."""

    def __init__(self, bus, node: "TwinNode"):
        super().__init__(bus)
        self._twin = node

    def send_message(self, can_id, data, remote=False):
        self._twin.send(can_id, bytes(data))

    def send_periodic(self, can_id, data, period, remote=False):
        return _PeriodicStub()


class TwinNode:
    """The twin as a CANopen/CiA 402 slave on ``bus``; see the module docstring."""

    def __init__(self, bus, session, *, frame_time_s=None, plant: LinearMotor | None = None,
                 eds_path: str | None = None):
        self.bus = bus
        self._recv0 = nonblocking_recv(bus)
        self.node_id = session.drive.node_id
        self.plant = plant or LinearMotor(session.motor, session.encoder, session.period_s, session.seed)
        self.resolution_m = session.encoder.resolution
        self._frame_time_s = frame_time_s or (lambda dlc: 0.0)
        self.od = p.import_eds(eds_path, self.node_id)
        self.network = _NodeNetwork(bus, self)
        self.local = canopen.LocalNode(self.node_id, self.od)
        self.network.add_node(self.local)
        self.local.add_read_callback(self._sdo_read)
        self.local.add_write_callback(self._sdo_write)
        self.sdo_block = SdoBlockServer(      # block transfer, which canopen's SdoServer lacks
            lambda i, s: self.local.get_data(i, s, check_readable=True),
            lambda i, s, d: self.local.set_data(i, s, d, check_writable=True),
            lambda d: self.send(p.SDO_TX_BASE + self.node_id, d), writable=writable_in(self.od))
        self._session = session
        n = self.node_id
        self.cob_sdo_rx, self.cob_emcy, self.cob_heartbeat = p.SDO_RX_BASE + n, p.EMCY_BASE + n, p.HEARTBEAT_BASE + n
        self.counts = {"sync": 0, "rpdo": 0, "tpdo": 0, "sdo": 0, "nmt": 0, "emcy": 0,
                       "heartbeat": 0, "ignored": 0, "malformed": 0, "sent": 0,
                       "tx_errors": 0}
        self.faults: list[tuple[float, int, str]] = []     # (time, EMCY code, text)
        self._tx_free_s = 0.0
        self._now = 0.0
        self._reset_application()
        self._boot()

    # ------------------------------------------------------------------ set-up and NMT

    def _initial_objects(self) -> dict:
        """Live object values (index, subindex) -> int: EDS defaults, then the session's."""
        s, res = self._session, self.resolution_m
        obj = {}
        for index in (p.ERROR_REGISTER, p.CYCLE_PERIOD, p.HEARTBEAT_TIME, p.WATCHDOG_CYCLES, p.ERROR_CODE,
                      p.ABORT_CONNECTION, p.CONTROLWORD, p.STATUSWORD, p.MODES_OF_OPERATION, p.MODES_DISPLAY,
                      p.POSITION_ACTUAL, p.FOLLOWING_ERROR_WINDOW, p.VELOCITY_ACTUAL, p.TARGET_TORQUE,
                      p.MAX_TORQUE, p.RATED_TORQUE, p.TORQUE_ACTUAL, p.TARGET_POSITION, p.TORQUE_OFFSET):
            obj[(index, 0)] = self.od[index].default
        for index in (p.SOFTWARE_POSITION_LIMIT, p.ENCODER_RESOLUTION, p.INTERPOLATION_PERIOD):
            for sub in (1, 2):
                obj[(index, sub)] = self.od[index][sub].default
        rated_N = s.drive.rated_force
        period_us = round(s.period_s * 1e6)
        obj[K_PERIOD] = period_us
        obj[K_WD] = s.drive.watchdog_cycles
        obj[K_RATED] = round(rated_N * 1000.0)                     # mN
        obj[K_MAX] = min(65535, round(s.motor.force_limit / rated_N * 1000.0))
        obj[K_FEW] = round(s.drive.following_error_limit / res)
        lo, hi = s.drive.position_limits
        obj[K_PMIN] = max(-2**31, round(lo / res))
        obj[K_PMAX] = min(2**31 - 1, round(hi / res))
        obj[(p.ENCODER_RESOLUTION, 1)] = round(1.0 / res)                   # increments per metre
        obj[(p.ENCODER_RESOLUTION, 2)] = 1
        return obj

    def _reset_application(self) -> None:
        self.obj = self._initial_objects()
        self.state = p.SWITCH_ON_DISABLED          # "not ready" passes at once: self-test is instant
        self._prev_cw = 0
        self._active_N = 0.0
        self._pending = None
        self._armed = False
        self._rpdo_missed = 0
        self._last_sync_s = None
        self._sync_origin_s, self._periods_run = 0.0, 0
        self._enabled_at_sync = False
        self._next_heartbeat_s = None
        self._maps_dirty = True
        self._rpdo_cob = -1
        self._tpdos = []
        self._cst = None
        self._derive()

    def _boot(self) -> None:
        """INITIALISING -> boot-up message -> PRE-OPERATIONAL (CiA 301)."""
        self.nmt_state = p.NMT_INITIALISING
        self.send(self.cob_heartbeat, b"\x00")
        self.nmt_state = p.NMT_PRE_OPERATIONAL

    def _on_nmt(self, data, now):
        if len(data) != 2:
            self.counts["malformed"] += 1
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        self.counts["nmt"] += 1
        if cmd == p.NMT_START:
            if self.nmt_state != p.NMT_OPERATIONAL:
                self._compile_pdos()
            self.nmt_state = p.NMT_OPERATIONAL
        elif cmd in (p.NMT_STOP, p.NMT_PREOP):
            self._leave_operational()
            self.nmt_state = p.NMT_STOPPED if cmd == p.NMT_STOP else p.NMT_PRE_OPERATIONAL
        elif cmd == p.NMT_RESET_NODE:
            self._leave_operational()
            self.local.data_store.clear()
            self._reset_application()
            self._boot()
        elif cmd == p.NMT_RESET_COMM:
            self._leave_operational()
            for index in [i for i in self.local.data_store if i < 0x2000]:
                del self.local.data_store[index]
            self._maps_dirty = True
            self._boot()
        else:
            self.counts["malformed"] += 1

    def _leave_operational(self) -> None:
        """NMT left operational: abort connection option 0x6007 = 2, disable voltage."""
        if self.nmt_state == p.NMT_OPERATIONAL and self.state in (p.OPERATION_ENABLED, p.QUICK_STOP_ACTIVE):
            self.state = p.SWITCH_ON_DISABLED
            self._update_statusword()
        self._active_N = 0.0
        self._pending = None
        self._last_sync_s = None

    # ------------------------------------------------------------------ PDO mapping

    def _param(self, index: int, subindex: int) -> int:
        obj = self.od[index]
        var = obj[subindex] if hasattr(obj, "subindices") else obj
        return var.decode_raw(self.local.get_data(index, subindex))

    def _compile_pdos(self) -> None:
        """Precompile the RPDO/TPDO mappings (from the OD as configured by SDO) for the SYNC path."""
        try:
            rpdo = read_map(self._param, self.od, "RPDO", 1)
        except MappingError:
            rpdo = None
        if rpdo is None or not rpdo.enabled:
            self._rpdo_cob, self._rpdo_dlc, self._rpdo_keys = -1, 0, ()
            rpdo = None
        if rpdo is not None:
            self._rpdo_cob = rpdo.cob_id
            self._rpdo_dlc = rpdo.dlc
            self._rpdo_struct = rpdo.struct()
            self._rpdo_keys = rpdo.keys
        # following error is checked against 0x607A only when the master sends it
        self._follows_position = K_TPOS in self._rpdo_keys
        # an RPDO may also map settings (0x6060 mode, 0x6072 max force): re-derive after it
        self._rpdo_sets_config = any(k not in _RPDO_COMMANDS for k in self._rpdo_keys)
        self._tpdos = []
        for n in range(1, 3):
            try:
                m = read_map(self._param, self.od, "TPDO", n)
            except MappingError:
                continue
            if m.enabled and 1 <= m.transmission <= 240:
                ranges = tuple(_int_range(e.bits, e.signed) for e in m.entries)
                self._tpdos.append((m.struct(), m.keys, picker(m.keys), ranges, m.cob_id, self._frame_time_s(m.dlc)))
        self._maps_dirty = False

    # ------------------------------------------------------------------ SDO callbacks

    def _sdo_read(self, index, subindex, od):
        return self.obj.get((index, subindex))

    def _sdo_write(self, index, subindex, od, data):
        key = (index, subindex)
        if p.RPDO_COMM <= index < p.RPDO_COMM + 0x400 or p.TPDO_COMM <= index < p.TPDO_COMM + 0x400:
            self._check_pdo_write(index, subindex, od.decode_raw(data))
            self._maps_dirty = True     # recompiled at the next SYNC / NMT start
            return
        if key not in self.obj:
            return
        value = od.decode_raw(data)
        if index == p.MODES_OF_OPERATION:
            if value not in (0, p.MODE_CST):
                raise SdoAbortedError(_ABORT_RANGE)      # only cyclic synchronous torque
            self.obj[K_MODED] = value
        elif index in (p.CYCLE_PERIOD, p.RATED_TORQUE) and value == 0:
            raise SdoAbortedError(_ABORT_TOO_LOW)
        self.obj[key] = value
        if index == p.CONTROLWORD:                       # acyclic controlword: acts at once
            self._apply_controlword(value)
        if index == p.HEARTBEAT_TIME:
            self._next_heartbeat_s = None
        self._derive()

    def _check_pdo_write(self, index, subindex, value):
        is_map = (p.RPDO_MAP <= index < p.RPDO_MAP + 0x200) or (p.TPDO_MAP <= index < p.TPDO_MAP + 0x200)
        if not is_map:
            return
        try:
            if subindex == 0:
                bits = sum(entry_from_word(self._param(index, i), self.od).bits for i in range(1, value + 1))
                if bits > 64:
                    raise MappingError("mapping longer than 8 bytes", 0x06040042)
            elif value:
                entry_from_word(value, self.od)
        except MappingError as exc:
            raise SdoAbortedError(exc.abort_code) from None

    # ------------------------------------------------------------------ frames in

    def handle(self, msg, now_s: float | None = None) -> None:
        """Process one received frame; never raises for bad frames (they are counted)."""
        now = msg.timestamp if now_s is None else now_s
        self._now = now
        cid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counts["ignored"] += 1
            return
        if cid == p.SYNC_COB:
            self.counts["sync"] += 1
            if self.nmt_state == p.NMT_OPERATIONAL:
                self._on_sync(now)
        elif cid == self._rpdo_cob:
            if self.nmt_state == p.NMT_OPERATIONAL:
                self._on_rpdo(msg.data)
            else:
                self.counts["ignored"] += 1
        elif cid == p.NMT_COB:
            self._on_nmt(msg.data, now)
        elif cid == self.cob_sdo_rx:
            if self.nmt_state == p.NMT_STOPPED:
                self.counts["ignored"] += 1
            elif msg.dlc != 8:
                self.counts["malformed"] += 1
                self._sdo_abort(msg.data, _ABORT_GENERAL)
            else:
                self.counts["sdo"] += 1
                if not self.sdo_block.handle(msg.data):
                    self.network.notify(cid, msg.data, now)
                if self._maps_dirty and self.nmt_state == p.NMT_OPERATIONAL:
                    self._compile_pdos()
        else:
            self.counts["ignored"] += 1
        if self._hb_s:
            self._heartbeat(now)

    def _sdo_abort(self, data, code):
        index = data[1] | data[2] << 8 if len(data) >= 3 else 0
        sub = data[3] if len(data) >= 4 else 0
        self.send(p.SDO_TX_BASE + self.node_id, struct.pack("<BHBI", 0x80, index, sub, code))

    def _on_rpdo(self, data) -> None:
        if len(data) != self._rpdo_dlc:
            self.counts["malformed"] += 1
            self._emcy(p.EMCY_PDO_LENGTH, p.ERR_COMMUNICATION, fault=False)
            return
        self.counts["rpdo"] += 1
        self._pending = self._rpdo_struct.unpack_from(data)

    def poll(self, now_s: float | None = None) -> None:
        """Handle the frames waiting on the bus, stamped with their own (virtual) time, or
        with ``now_s``: the in-process master passes its cycle's scheduled SYNC time, so in
        realtime (where the virtual bus stamps wall time) the twin still lives exactly the
        periods that passed, skipped cycles included.

        Stops after a SYNC: in lockstep the master sends nothing after it until it has the
        TPDO, so looking for more would only cost an empty read per cycle.
        """
        recv, handle = self._recv0, self.handle
        msg = recv()
        while msg is not None:
            handle(msg, now_s)
            if msg.arbitration_id == p.SYNC_COB:
                return
            msg = recv()

    def tick(self, now_s: float) -> None:
        """Time passes without frames: SYNC watchdog and heartbeat."""
        self._now = now_s
        last = self._last_sync_s
        if (last is not None and self.state == p.OPERATION_ENABLED
                and now_s - last > self._wd_cycles * self._period_s):
            # the force was held until the watchdog fired: the motor lives through that time
            period = self._period_s
            due = round((last + self._wd_cycles * period - self._sync_origin_s) / period)
            for _ in range(max(0, due - self._periods_run)):
                self.plant.advance(self._active_N, period)
            self._periods_run = max(due, self._periods_run)
            self._fault(p.EMCY_SYNC_LOST)
            self._last_sync_s = None
        if self._hb_s:
            self._heartbeat(now_s)

    def serve(self, stop: threading.Event, tick_s: float = 0.002) -> None:
        """Run as a node on a real bus until ``stop`` is set (a thread or ``motor-twin drive``)."""
        clock = time.monotonic
        while not stop.is_set():
            msg = self.bus.recv(tick_s)
            now = clock()
            if msg is not None:
                self.handle(msg, now)
            self.tick(now)

    # ------------------------------------------------------------------ the SYNC cycle

    @property
    def period_s(self) -> float:
        return self._period_s

    def _derive(self) -> None:
        """Cache what the SYNC path needs from the live objects (after any write)."""
        obj = self.obj
        self._period_s = obj[K_PERIOD] * 1e-6
        self._wd_cycles = obj[K_WD]
        rated_N = obj[K_RATED] * 1e-3
        self._N_per_permille = rated_N * 1e-3
        self._permille_per_N = 1000.0 / rated_N
        self._inc_per_m = 1.0 / self.resolution_m
        self._hb_s = obj[K_HB] * 1e-3
        self._pos_lo, self._pos_hi = obj[K_PMIN], obj[K_PMAX]
        self._following_window = obj[K_FEW]
        self._max_permille = obj[K_MAX]
        cst = obj[K_MODE] == p.MODE_CST
        if cst != self._cst:
            self._cst = cst
            self._update_statusword()           # bit 12 follows the mode

    def _on_sync(self, now: float) -> None:
        if self._maps_dirty:
            self._compile_pdos()
        obj, plant = self.obj, self.plant
        period = self._period_s
        last = self._last_sync_s
        # the watchdog guards a drive that was enabled at the last SYNC too (one enabled by SDO
        # since then was not waiting for SYNCs)
        enabled = self.state == p.OPERATION_ENABLED and self._enabled_at_sync
        if last is None or (not enabled and now - last > self._wd_cycles * period):
            self._sync_origin_s, self._periods_run = now, 0      # first SYNC, or SYNC came back
        else:
            # Advance by the whole cycle periods (0x1006) since the first SYNC, holding the
            # force: a SYNC the master skipped is time the motor still lives through. Counting
            # from the origin means jitter in the arrival time (wall clock over a websocket)
            # is rounded away and never accumulates; lockstep timestamps are exact.
            due = round((now - self._sync_origin_s) / period)
            gap = due - self._periods_run
            if enabled and gap > self._wd_cycles:
                # SYNC stayed away longer than the watchdog (the master stalled, and nothing
                # called tick() meanwhile): the drive held the force until its watchdog fired,
                # then faulted, and the motor coasted for the rest of the gap.
                for _ in range(self._wd_cycles):
                    plant.advance(self._active_N, period)
                self._now = last + self._wd_cycles * period
                self._fault(p.EMCY_SYNC_LOST)
                self._now = now
                gap = min(gap - self._wd_cycles, round(1.0 / period))   # coast at most 1 s
            for _ in range(gap):
                plant.advance(self._active_N, period)
            self._periods_run = max(due, self._periods_run)
        self._last_sync_s = now
        pending, self._pending = self._pending, None
        if self._armed and self.state == p.OPERATION_ENABLED:          # RPDO watchdog
            if pending is None:
                self._rpdo_missed += 1
                if self._rpdo_missed >= self._wd_cycles:
                    self._fault(p.EMCY_RPDO_TIMEOUT)
            else:
                self._rpdo_missed = 0
        counts = plant.encoder_counts()
        obj[K_POS] = counts                 # out-of-range values are clamped when packed
        obj[K_VEL] = round(plant.velocity_m_s * self._inc_per_m)
        # force actual: what the drive held since the last SYNC (its limit applied)
        obj[K_TQ] = round(plant.clamp(self._active_N) * self._permille_per_N)
        if pending is not None:                 # the RPDO received since SYNC k-1 takes effect
            obj.update(zip(self._rpdo_keys, pending))
            if self._rpdo_sets_config:
                self._settings_from_rpdo()
            if obj[K_CW] != self._prev_cw:
                self._apply_controlword(obj[K_CW])
            if self.state == p.OPERATION_ENABLED:
                self._armed = True
        limited = False
        if self.state == p.OPERATION_ENABLED:
            target = obj[K_TARGET] + obj[K_OFFSET]            # per mille of 0x6076
            fault = self._protection_fault(counts, target)
            if fault:
                self._fault(fault)
            elif self._cst:
                force = target * self._N_per_permille
                self._active_N = force
                limited = force > plant.force_limit_N or -force > plant.force_limit_N
            else:
                self._active_N = 0.0
        else:
            self._active_N = 0.0
        sw = self._statusword
        obj[K_SW] = sw | p.SW_INTERNAL_LIMIT if limited else sw
        self._enabled_at_sync = self.state == p.OPERATION_ENABLED
        for st, keys, pick, ranges, cob_id, duration in self._tpdos:
            try:
                data = st.pack(*pick(obj))
            except struct.error:              # a value outside its type: clamp, never crash
                data = st.pack(*[max(lo, min(hi, int(obj[k]))) for k, (lo, hi) in zip(keys, ranges)])
            self._send_msg(Frame(cob_id, data), duration)
        self.counts["tpdo"] += len(self._tpdos)

    def _settings_from_rpdo(self) -> None:
        """An RPDO that maps settings: the same rules as an SDO write, but a PDO cannot be
        refused, so a mode other than 0 / 10 is dropped (the previous one stays), counted."""
        obj = self.obj
        if obj[K_MODE] in (0, p.MODE_CST):
            obj[K_MODED] = obj[K_MODE]
        else:
            obj[K_MODE] = obj[K_MODED]
            self.counts["malformed"] += 1
        self._derive()

    def _protection_fault(self, counts: int, target_permille: int) -> int:
        """The EMCY code of the protection that trips this cycle, or 0."""
        if not self._pos_lo <= counts <= self._pos_hi:
            return p.EMCY_POSITION_LIMIT
        if self._follows_position and self._armed and \
                abs(counts - self.obj[K_TPOS]) > self._following_window:
            return p.EMCY_FOLLOWING_ERROR
        if abs(target_permille) > self._max_permille:
            return p.EMCY_EXCESS_FORCE
        return 0

    def _apply_controlword(self, cw: int) -> None:
        old = self.state
        new = next_state(old, cw, self._prev_cw)
        self._prev_cw = cw
        if new == old:
            return
        self.state = new
        if new != p.OPERATION_ENABLED:
            self._active_N = 0.0
            self._armed = False
            self._rpdo_missed = 0
        self._update_statusword()
        if old == p.FAULT:                                 # fault reset: EMCY "error reset"
            self.obj[K_ERR] = 0
            self.obj[K_ERRREG] = 0
            self._emcy(p.EMCY_NO_ERROR, 0, fault=False)

    def _fault(self, code: int) -> None:
        """Fault reaction: force to zero now, statusword fault, EMCY."""
        self.state = p.FAULT
        self._active_N = 0.0
        self._armed = False
        self._rpdo_missed = 0
        self.obj[K_ERR] = code
        register = p.ERR_GENERIC | (p.ERR_COMMUNICATION if code < 0x8300 else p.ERR_PROFILE)
        self.obj[K_ERRREG] = register
        self.faults.append((self._now, code, p.emcy_text(code)))
        self._emcy(code, register, fault=True)
        self._update_statusword()

    def _emcy(self, code: int, register: int, fault: bool) -> None:
        self.counts["emcy"] += 1
        self.send(self.cob_emcy, struct.pack("<HB5x", code, register))

    def _update_statusword(self) -> None:
        """0x6041 from the state and the mode; called whenever either changes. The SYNC path
        adds bit 11 (internal limit) for the cycle it applies to."""
        state = self.state
        sw = p.STATE_BITS[state] | p.SW_REMOTE
        if state in (p.SWITCHED_ON, p.OPERATION_ENABLED, p.QUICK_STOP_ACTIVE):
            sw |= p.SW_VOLTAGE_ENABLED
        if state == p.OPERATION_ENABLED and self._cst:
            sw |= p.SW_TARGET_USED
        self._statusword = self.obj[K_SW] = sw

    def _heartbeat(self, now: float) -> None:
        period = self._hb_s
        if not period:
            return
        due = self._next_heartbeat_s
        if due is None:
            self._next_heartbeat_s = now + period
        elif now >= due:
            self._next_heartbeat_s = due + period * max(1, math.ceil((now - due) / period))
            self.counts["heartbeat"] += 1
            self.send(self.cob_heartbeat, bytes([self.nmt_state]))

    # ------------------------------------------------------------------ frames out

    def send(self, can_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        self._send_msg(msg, self._frame_time_s(len(data)))

    def _send_msg(self, msg, duration_s: float) -> None:
        start = self._now if self._now > self._tx_free_s else self._tx_free_s
        self._tx_free_s = msg.timestamp = start + duration_s       # end of frame = arrival time
        self.counts["sent"] += 1
        try:
            self.bus.send(msg)
        except can.CanError:                     # a lost transmit is not a crash; the master notices
            self.counts["tx_errors"] += 1

    def stats(self) -> dict:
        return {"node_id": self.node_id, "nmt": p.NMT_NAMES.get(self.nmt_state, hex(self.nmt_state)),
                "state": self.state, "frames": dict(self.counts),
                "faults": [{"t_s": t, "emcy": f"0x{c:04X}", "text": txt} for t, c, txt in self.faults]}
