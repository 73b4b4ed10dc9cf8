"""The twin drive node on a CAN bus: the communication shell around the drive logic.

What a master sees on the bus (node id N, CiA 301 predefined connection set):

- NMT (COB 0x000): boot-up (0x700+N, [0]) at start, pre-operational / operational /
  stopped, reset node / communication; heartbeat 0x700+N every 0x1017 ms.
- SDO server (0x600+N -> 0x580+N) over the object dictionary of ``motor_twin.eds``
  (canopen's LocalNode/SdoServer does expedited and segmented transfer, ``sdo_block``
  block transfer; live objects are served from here).
- On SYNC (0x080), in NMT operational: advance the plant with the force that became
  active at the previous SYNC, sample the encoder, apply the RPDO received since the
  previous SYNC (synchronous RPDO: a command written after SYNC k-1 drives the plant
  from SYNC k on -- the timing of ``drivers.direct.DirectDrive``), run the protections
  (``drivers.twin.logic``), then send the TPDOs (``drivers.twin.pdo_engine``).
- Bad frames never raise: unknown COB-IDs, error, remote and 29-bit frames are counted;
  an RPDO of the wrong length gets EMCY 0x8210, an SDO request that is not 8 bytes an
  SDO abort; all counted.

How far one SYNC moves the motor is the node's ``clock``:

- ``lockstep``: exactly one cycle period (0x1006) per SYNC. Wall time never moves the
  motor, so a master in another process, or slowed by a loaded machine, gets the same
  motion as one in this process -- frame for frame.
- ``realtime``: the whole periods that passed since the first SYNC, by the node's
  ``now``: a SYNC the master skipped is time the motor still lives through, and a SYNC
  that stays away longer than 0x2000 cycles faults the drive (EMCY 0x8100), at the next
  SYNC or at ``tick``.

``handle(msg, now_s)`` takes each frame with the node's time: whoever attaches the node
chooses it (the frame's own timestamp on the in-process bus in virtual time, the local
monotonic clock when serving a real bus). Outgoing frames carry that time; the in-process
bus turns it into the frame's end on the wire.
"""

from __future__ import annotations

import math
import struct
import threading

import can
import canopen
from canopen.sdo import SdoAbortedError

from drivers.bus_capabilities import capabilities_of
from drivers.protocol import profile as p
from drivers.protocol.drive_objects import drive_objects
from drivers.protocol.eds import import_eds
from drivers.protocol.frame import Frame
from drivers.protocol.pdo import MAX_PDO_BITS, MappingError, entry_from_word
from drivers.twin.logic import DriveLogic, Settings
from drivers.twin.pdo_engine import PdoEngine
from drivers.twin.sdo_block import SdoBlockServer, writable_in
from drivers.twin.serve_loop import serve_nodes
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
K_ABORT = (p.ABORT_CONNECTION, 0)
K_QS_OPTION = (p.QUICK_STOP_OPTION, 0)
K_CONSUMER = (p.HEARTBEAT_CONSUMER, 1)
K_SI_UNIT = (p.SI_UNIT_POSITION, 0)

_ABORT_GENERAL = 0x08000000
_ABORT_RANGE = 0x06090030
_ABORT_TOO_HIGH = 0x06090031
_ABORT_TOO_LOW = 0x06090032
_ABORT_MAX_BELOW_MIN = 0x06090036
_ABORT_STATE = 0x08000022          # data cannot be transferred in the present device state
WATCHDOG_RANGE = (1, 10000)        # 0x2000, as drive.watchdog_cycles
CLOCKS = ("lockstep", "realtime")


# Serving in lockstep, the wall clock only tells a master that is gone (one that is slow is
# watched on SYNC time at 0x1016's time): it waits at least this long, for on a loaded machine a
# live lockstep master, or the relay between processes, falls silent for longer than 50 ms at
# times (104 ms seen over python-can-remote here)
WALL_SILENCE_MIN_S = 0.25

# what the drive did on losing its master, by 0x6007 (CiA 402 abort connection option code)
_LOSS_REACTIONS = {0: "no reaction of its own (0x6007 = 0)", 1: "fault (0x6007 = 1)",
                   2: "disable voltage (0x6007 = 2)", 3: "quick stop (0x6007 = 3)"}


def _bus_is_down(exc: BaseException) -> bool:
    """A send refused because the interface is down (ENETDOWN), not one lost frame."""
    return getattr(exc, "error_code", None) == 100 or "Network is down" in str(exc)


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

    def __init__(self, bus, session, *, clock: str = "lockstep", plant: LinearMotor | None = None,
                 eds_path: str | None = None):
        if clock not in CLOCKS:
            raise ValueError(f"clock: {clock!r}; choose from {', '.join(CLOCKS)}")
        self.bus = bus
        self.clock = clock
        self.node_id = session.drive.node_id
        self.plant = plant or LinearMotor(session.motor, session.encoder, session.period_s, session.seed)
        self.resolution_m = session.encoder.resolution      # the encoder's increment
        self.od = import_eds(eds_path, self.node_id)
        self.units_per_count = self._position_units()
        self.unit_m = self.resolution_m / self.units_per_count   # metres per unit of 0x6064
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
        self._pdo_fd = session.bus.fd          # TPDOs in CAN FD frames (it takes RPDOs either way)
        n = self.node_id
        self.cob_sdo_rx, self.cob_emcy, self.cob_heartbeat = p.SDO_RX_BASE + n, p.EMCY_BASE + n, p.HEARTBEAT_BASE + n
        self.counts = {"sync": 0, "rpdo": 0, "tpdo": 0, "sdo": 0, "nmt": 0, "emcy": 0,
                       "heartbeat": 0, "heartbeat_in": 0, "ignored": 0, "malformed": 0, "sent": 0,
                       "tx_errors": 0, "foreign_sync": 0, "duplicate_rpdo": 0}
        # a SYNC's time is the master's cycle time (lockstep, on a bus with a virtual time line)
        self._cycle_times = clock == "lockstep" and capabilities_of(bus).virtual_time
        self.heartbeat_losses: list[tuple[float, int]] = []   # (when, the node that went silent)
        self.notices: list[str] = []         # what the node had to tell its user, one line each
        self.on_notice = None                # called with each of them as it happens (a terminal)
        # serving a bus in lockstep from a process of its own, the consumer also runs on the wall clock
        self._wall_watch = False
        # Serving with other nodes (drivers.twin.node_group): the TPDOs of a SYNC go into this
        # list, and the group sends every node's in the order the bus's arbitration gives them.
        self.tpdo_outbox: list | None = None
        self.logic = DriveLogic(self._emcy)
        self.pdo = PdoEngine()
        self._now = 0.0
        self._reset_application()
        self._boot()

    # ------------------------------------------------------------------ what others may read

    @property
    def state(self) -> str:
        """The CiA 402 state."""
        return self.logic.state

    @property
    def faults(self) -> list[tuple[float, int, str]]:
        return self.logic.faults

    @property
    def applied_force_N(self) -> float:
        """The force the drive holds now (zero whenever it is not enabled)."""
        return self.logic.applied_N

    @property
    def period_s(self) -> float:
        return self._period_s

    def true_parameters(self) -> tuple[float, ...]:
        """The plant's true parameters now: the twin's probe for a report (a real drive has none)."""
        return self.plant.true_parameters

    def object_value(self, index: int, subindex: int = 0) -> int:
        """A live object as an SDO upload would read it now."""
        return self._sdo_read(index, subindex, None)

    # ------------------------------------------------------------------ set-up and NMT

    def _position_units(self) -> float:
        """Position units (0x6064, 0x607A, 0x607D, 0x6065) per encoder increment: the EDS's
        factor group if it has one (a drive that counts in 0x60A8 units), else 1 (increments)."""
        od = self.od
        if p.FEED_CONSTANT not in od or p.ENCODER_RESOLUTION not in od:
            return 1.0
        gear = (od[p.GEAR_RATIO][1].default, od[p.GEAR_RATIO][2].default) if p.GEAR_RATIO in od else (1, 1)
        return p.units_per_increment(od[p.ENCODER_RESOLUTION][1].default, od[p.ENCODER_RESOLUTION][2].default,
                                     *gear, od[p.FEED_CONSTANT][1].default, od[p.FEED_CONSTANT][2].default)

    def _initial_objects(self) -> dict:
        """Live object values (index, subindex) -> int: EDS defaults, then the session's."""
        s = self._session
        res = self.unit_m                  # metres per position unit
        obj = {}
        for index in (p.CYCLE_PERIOD, p.HEARTBEAT_TIME, p.WATCHDOG_CYCLES, p.ABORT_CONNECTION, p.CONTROLWORD,
                      p.MODES_OF_OPERATION, p.MODES_DISPLAY, p.POSITION_ACTUAL, p.FOLLOWING_ERROR_WINDOW,
                      p.VELOCITY_ACTUAL, p.TARGET_TORQUE, p.MAX_TORQUE, p.RATED_TORQUE, p.TORQUE_ACTUAL,
                      p.TARGET_POSITION, p.TORQUE_OFFSET, p.QUICK_STOP_OPTION):
            obj[(index, 0)] = self.od[index].default
        obj[K_CONSUMER] = self.od[p.HEARTBEAT_CONSUMER][1].default
        for index in (p.SOFTWARE_POSITION_LIMIT, p.ENCODER_RESOLUTION, p.INTERPOLATION_PERIOD):
            for sub in (1, 2):
                obj[(index, sub)] = self.od[index][sub].default
        given = drive_objects(s, metres_per_unit=res)
        for key in (K_PERIOD, K_WD, K_RATED, K_FEW):
            obj[key] = round(given[key])
        obj[K_MAX] = min(65535, round(given[K_MAX]))
        obj[K_PMIN] = max(-2**31, round(given[K_PMIN]))
        obj[K_PMAX] = min(2**31 - 1, round(given[K_PMAX]))
        if self.units_per_count == 1.0 and p.FEED_CONSTANT not in self.od:
            for sub in (1, 2):                                 # increments per metre
                obj[(p.ENCODER_RESOLUTION, sub)] = round(given[(p.ENCODER_RESOLUTION, sub)])
            # 0x60A8: the unit of 0x6064 is one encoder increment; CiA 402 can say so only for a
            # power of ten of metres (0 = not given, for any other resolution)
            exponent = round(math.log10(res))
            obj[K_SI_UNIT] = ((exponent & 0xFF) << 24 | 0x01 << 16) if abs(10.0 ** exponent - res) < 1e-9 * res else 0
        else:                                   # the drive's own factor group and unit (its EDS)
            obj[K_SI_UNIT] = self.od[p.SI_UNIT_POSITION].default if p.SI_UNIT_POSITION in self.od else 0
        obj[K_SW] = obj[K_ERR] = obj[K_ERRREG] = 0        # the logic's; filled at each SYNC
        return obj

    def _reset_application(self) -> None:
        self.obj = self._initial_objects()
        self.logic.reset()
        self._pending = {}                  # RPDO COB-ID -> values received since the last SYNC
        self._last_sync_s = None
        self._sync_origin_s, self._periods_run = 0.0, 0
        self._next_heartbeat_s = None
        self._consumed = {}                 # heartbeat COB-ID watched -> (timeout s, last seen or None)
        self._wall_heard = {}               # heartbeat COB-ID watched -> wall time last heard (serve)
        self._wall_sync_s = None            # wall time of the last SYNC (serve)
        self._maps_dirty = True
        self.pdo = PdoEngine()
        self._derive()

    def _boot(self) -> None:
        """INITIALISING -> boot-up message -> PRE-OPERATIONAL (CiA 301)."""
        self.nmt_state = p.NMT_INITIALISING
        self.send(self.cob_heartbeat, b"\x00")
        self.nmt_state = p.NMT_PRE_OPERATIONAL

    def _on_nmt(self, data):
        if len(data) != 2:
            self.counts["malformed"] += 1
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.node_id):
            return
        self.counts["nmt"] += 1
        # a master that commands NMT is there and says what it wants: its heartbeat is watched
        # again from its next one (a clean stop, NMT pre-operational, is not a lost master)
        self._consumed = {cob: (timeout, None) for cob, (timeout, _) in self._consumed.items()}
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
        if self.nmt_state == p.NMT_OPERATIONAL:
            self.logic.disable_voltage()
        self._pending = {}
        self._last_sync_s = None

    # ------------------------------------------------------------------ PDO mapping and settings

    def _param(self, index: int, subindex: int) -> int:
        obj = self.od[index]
        var = obj[subindex] if hasattr(obj, "subindices") else obj
        return var.decode_raw(self.local.get_data(index, subindex))

    def _compile_pdos(self) -> None:
        """Precompile the RPDO/TPDO mappings (from the OD as configured by SDO) for the SYNC path."""
        self.pdo.compile(self._param, self.od)
        self._maps_dirty = False
        self._derive()                 # the following-error check depends on the mapping

    def _derive(self) -> None:
        """Cache what the SYNC path needs from the live objects (after any write)."""
        obj = self.obj
        self._period_s = obj[K_PERIOD] * 1e-6
        self._wd_cycles = obj[K_WD]
        rated_N = obj[K_RATED] * 1e-3
        self._permille_per_N = 1000.0 / rated_N
        self._inc_per_m = 1.0 / self.unit_m           # position units per metre
        self._hb_s = obj[K_HB] * 1e-3
        self._abort_option = obj[K_ABORT]
        word = obj[K_CONSUMER]               # CiA 301: node id << 16 | time in ms; 0 = unused
        watched = {p.HEARTBEAT_BASE + (word >> 16 & 0x7F): (word & 0xFFFF) * 1e-3} if word & 0xFFFF else {}
        self._consumed = {cob: (timeout, self._consumed.get(cob, (0, None))[1]) for cob, timeout in watched.items()}
        max_force_N = obj[K_MAX] * rated_N * 1e-3
        self.logic.configure(Settings(
            cst=obj[K_MODE] == p.MODE_CST, max_permille=obj[K_MAX], following_window_inc=obj[K_FEW],
            position_min_inc=obj[K_PMIN], position_max_inc=obj[K_PMAX], watchdog_cycles=self._wd_cycles,
            N_per_permille=rated_N * 1e-3, force_limit_N=self.plant.force_limit_N,
            follows_position=self.pdo.follows_position,
            quick_stop_option=obj[K_QS_OPTION],
            quick_stop_force_N=min(max_force_N, self.plant.force_limit_N),
            # the drive's own velocity loop, tuned to its axis at commissioning: half the
            # velocity taken out per cycle, a well-damped stop at any rate
            quick_stop_gain_N_s_m=0.5 * self.plant.mass_kg / self._period_s,
            # at rest: one encoder increment per cycle, or 2 mm/s, whichever is more (a drive's
            # velocity threshold, 0x606F: below it the force offset the loop holds is not motion)
            rest_velocity_m_s=max(self.resolution_m / self._period_s, 2e-3)))

    # ------------------------------------------------------------------ SDO callbacks

    def _sdo_read(self, index, subindex, od):
        key = (index, subindex)
        if key == K_SW:
            return self.logic.current_statusword()
        if key == K_ERR:
            return self.logic.error_code
        if key == K_ERRREG:
            return self.logic.error_register
        if key == K_TQ:                       # what the drive holds now (zero once it faulted)
            return round(self.plant.clamp(self.logic.applied_N) * self._permille_per_N)
        return self.obj.get(key)

    def _sdo_write(self, index, subindex, od, data):
        key = (index, subindex)
        if p.RPDO_COMM <= index < p.RPDO_COMM + 0x400 or p.TPDO_COMM <= index < p.TPDO_COMM + 0x400:
            self._check_pdo_write(index, subindex, od.decode_raw(data))
            self._maps_dirty = True     # recompiled at the next SYNC / NMT start
            return
        if key not in self.obj:
            return
        value = od.decode_raw(data)
        self._check_setting(key, value)       # refused: the abort code, the old value kept
        if index == p.MODES_OF_OPERATION:
            self.obj[K_MODED] = value
        self.obj[key] = value
        if index == p.CONTROLWORD:                       # acyclic controlword: acts at once
            self.logic.controlword(value)
        if index == p.HEARTBEAT_TIME:
            self._next_heartbeat_s = None
        self._derive()

    def _check_setting(self, key, value) -> None:
        """A setting the drive runs on, checked as the config checks the session value it
        comes from (motor_twin/config/schema.py): outside its range an SDO abort (CiA 301 codes),
        so a master cannot write what no session could ask for."""
        index = key[0]
        if index == p.MODES_OF_OPERATION and value not in (0, p.MODE_CST):
            raise SdoAbortedError(_ABORT_RANGE)          # only cyclic synchronous torque
        if index in (p.CYCLE_PERIOD, p.RATED_TORQUE) and value == 0:
            raise SdoAbortedError(_ABORT_TOO_LOW)
        if index == p.CYCLE_PERIOD and self.nmt_state == p.NMT_OPERATIONAL and value != self.obj[key]:
            # the period is the motion per SYNC (lockstep) and the watchdogs' unit: it changes
            # only while no PDO runs (CiA 301 "not in the present device state")
            raise SdoAbortedError(_ABORT_STATE)
        if index == p.WATCHDOG_CYCLES:                   # drive.watchdog_cycles: 1-10000
            if value < WATCHDOG_RANGE[0]:
                raise SdoAbortedError(_ABORT_TOO_LOW)
            if value > WATCHDOG_RANGE[1]:
                raise SdoAbortedError(_ABORT_TOO_HIGH)
        if index == p.FOLLOWING_ERROR_WINDOW and value == 0:     # drive.following_error_limit > 0
            raise SdoAbortedError(_ABORT_TOO_LOW)
        if index == p.ABORT_CONNECTION and value not in (0, 1, 2, 3):
            raise SdoAbortedError(_ABORT_RANGE)          # none, fault, disable voltage, quick stop
        if index == p.QUICK_STOP_OPTION and value not in (0, 1, 2, 3, 5, 6, 7):
            raise SdoAbortedError(_ABORT_RANGE)          # the options this drive carries out
        if key == K_CONSUMER and value & 0xFFFF and not 1 <= (value >> 16 & 0xFF) <= 127:
            raise SdoAbortedError(_ABORT_RANGE)          # a heartbeat to watch needs a node id
        if key == K_PMIN and value >= self.obj[K_PMAX] or key == K_PMAX and value <= self.obj[K_PMIN]:
            raise SdoAbortedError(_ABORT_MAX_BELOW_MIN)

    def _check_pdo_write(self, index, subindex, value):
        is_map = (p.RPDO_MAP <= index < p.RPDO_MAP + 0x200) or (p.TPDO_MAP <= index < p.TPDO_MAP + 0x200)
        if not is_map:
            return
        try:
            if subindex == 0:
                bits = sum(entry_from_word(self._param(index, i), self.od).bits for i in range(1, value + 1))
                if bits > (MAX_PDO_BITS if self._pdo_fd else 64):       # a CAN FD frame, or a classical one
                    raise MappingError("mapping longer than the frame", 0x06040042)
            elif value:
                entry_from_word(value, self.od)
        except MappingError as exc:
            raise SdoAbortedError(exc.abort_code) from None

    # ------------------------------------------------------------------ frames in

    def handle(self, msg, now_s: float | None = None) -> None:
        """Process one received frame; never raises for bad frames (they are counted)."""
        now = msg.timestamp if now_s is None else now_s
        self._now = now
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counts["ignored"] += 1
            return
        cid = msg.arbitration_id
        if cid == p.SYNC_COB:
            self._wall_sync_s = now                  # (read only when serving: then ``now`` is wall time)
            if msg.dlc > 1:                          # CiA 301: no data, or a 1-byte counter
                self.counts["malformed"] += 1
            elif self.nmt_state != p.NMT_OPERATIONAL:
                self.counts["sync"] += 1
            elif self._foreign_sync(now):
                self.counts["foreign_sync"] += 1
            else:
                self.counts["sync"] += 1
                self._on_sync(now)
        elif cid in self.pdo.rpdos:
            if self.nmt_state == p.NMT_OPERATIONAL:
                self._on_rpdo(cid, msg.data)
            else:
                self.counts["ignored"] += 1
        elif cid == p.NMT_COB:
            self._on_nmt(msg.data)
        elif cid in self._consumed:                    # a heartbeat this drive watches
            self._consumed[cid] = (self._consumed[cid][0], self._drive_time(now))
            self._wall_heard[cid] = now
            self.counts["heartbeat_in"] += 1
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
        if self._consumed and cid == p.SYNC_COB:    # the consumer's timer runs on the SYNC path
            self._watch_heartbeats(now)             # (and on tick(), serving a real bus)

    def _foreign_sync(self, now: float) -> bool:
        """Whether this SYNC is not the master's cycle. Every SYNC looks alike (COB-ID 0x080,
        no data), so only its time can tell, and only where time is the master's cycle time:
        in lockstep on the in-process bus in virtual time the master's SYNC k ends at
        t0 + k Ts plus at most a heartbeat's wire time, so two of its SYNCs are never less
        than half a period apart; a SYNC that is (a second producer, a replayed log, a test
        tool) would move the motor one period more than the master counts and leave every
        later cycle one behind. It is counted and otherwise ignored: no motion, no TPDO, no
        watchdog step. Elsewhere (realtime: the local clock; lockstep over a real bus: a
        master as fast as it can) a SYNC's time says nothing about whose it is."""
        last = self._last_sync_s
        return self._cycle_times and last is not None and now - last < 0.5 * self._period_s

    def _drive_time(self, now: float) -> float:
        """The clock the drive's timers run on: ``now`` in realtime; in lockstep the time its
        SYNCs have counted, so a master that is slow in wall time (another process, a loaded
        machine) is never taken for a lost one -- and without SYNCs nothing moves anyway."""
        if self.clock == "realtime":
            return now
        return self._periods_run * self._period_s

    def _watch_heartbeats(self, now: float) -> None:
        """CiA 301 heartbeat consumer: a watched producer silent past its time is a heartbeat
        event (EMCY 0x8130); the drive then reacts as 0x6007 says (CiA 402)."""
        now = self._drive_time(now)
        for cob, (timeout, seen) in self._consumed.items():
            if seen is not None and now - seen > timeout:
                self._consumed[cob] = (timeout, None)         # one event, until it is heard again
                self.heartbeat_losses.append((seen + timeout, cob - p.HEARTBEAT_BASE))
                self._emcy(p.EMCY_HEARTBEAT, p.ERR_GENERIC | p.ERR_COMMUNICATION)
                self.logic.lost_connection(self._abort_option, seen + timeout)

    def _wall_silence(self, now: float) -> list[tuple[int, float, float]]:
        """Serving in lockstep: the watched producers silent -- no heartbeat of theirs and no
        SYNC -- for longer than their consumer time of wall time (CiA 301 times the consumer in
        real time), and at least ``WALL_SILENCE_MIN_S``, as (COB-ID, timeout s, silence s). The
        SYNC counts because the master that sends it is there, whatever it does with its
        heartbeat; a producer not heard since the last NMT command is not watched yet."""
        sync, heard, out = self._wall_sync_s, self._wall_heard, []
        for cob, (timeout, seen) in self._consumed.items():
            last = heard.get(cob)
            if seen is None or last is None:
                continue
            if sync is not None and sync > last:
                last = sync
            if now - last > (timeout if timeout > WALL_SILENCE_MIN_S else WALL_SILENCE_MIN_S):
                out.append((cob, timeout, now - last))
        return out

    def _lost_on_wall_clock(self, cob: int, timeout_s: float, silent_s: float) -> None:
        """A master gone while this lockstep drive serves its bus: the heartbeat event
        (EMCY 0x8130), the reaction 0x6007 asks for, carried out to its end at once (no SYNC
        will come to pace it), then NMT pre-operational, as CiA 301's error behaviour 0x1029
        has a communication error do by default. The next master finds the axis at rest (a
        quick stop), no force held, the drive not enabled; one line says so."""
        t_s = self._periods_run * self._period_s          # the cycle time its SYNCs counted
        node = cob - p.HEARTBEAT_BASE
        self._consumed[cob] = (timeout_s, None)               # one event, until it is heard again
        self.heartbeat_losses.append((t_s, node))
        self._emcy(p.EMCY_HEARTBEAT, p.ERR_GENERIC | p.ERR_COMMUNICATION)
        enabled = self.logic.enabled
        self.logic.lost_connection(self._abort_option, t_s)
        self._brake_to_rest()
        if self.nmt_state == p.NMT_OPERATIONAL:
            self._leave_operational()
            self.nmt_state = p.NMT_PRE_OPERATIONAL
        if not enabled:
            reaction = "it was not enabled"
        else:
            reaction = _LOSS_REACTIONS.get(self._abort_option, "no reaction of its own")
            at_rest = abs(self.plant.velocity_m_s) <= self.logic.settings.rest_velocity_m_s
            reaction += ", the axis at rest" if at_rest else ", the axis coasting"
        self._notice(f"node {self.node_id} lost its master: node {node} silent for {silent_s * 1e3:.0f} ms of wall "
                     f"time (no heartbeat, no SYNC; 0x1016: {timeout_s * 1e3:g} ms, on the wall clock at least "
                     f"{WALL_SILENCE_MIN_S * 1e3:g} ms); {reaction}, EMCY 0x8130 sent; "
                     f"now NMT {p.NMT_NAMES.get(self.nmt_state, hex(self.nmt_state))}, {self.state}, "
                     f"force actual {self.object_value(p.TORQUE_ACTUAL)}: ready for the next master")

    def _brake_to_rest(self) -> None:
        """Lockstep: the quick stop of a lost master, lived through in the drive's own cycle
        periods now (at most 10 s of them) -- the braking a real drive's clock would carry out,
        so the axis is not left moving for whoever connects next."""
        logic, plant, period = self.logic, self.plant, self._period_s
        rest_m_s = logic.settings.rest_velocity_m_s
        for _ in range(round(10.0 / period)):
            if logic.state != p.QUICK_STOP_ACTIVE or abs(plant.velocity_m_s) <= rest_m_s:
                break
            logic.brake(plant.velocity_m_s)
            plant.advance(logic.applied_N, period)
        self._sample_encoder()              # what the next master reads before its first SYNC

    def _notice(self, text: str) -> None:
        self.notices.append(text)
        if self.on_notice is not None:
            self.on_notice(text)

    def _sdo_abort(self, data, code):
        index = data[1] | data[2] << 8 if len(data) >= 3 else 0
        sub = data[3] if len(data) >= 4 else 0
        self.send(p.SDO_TX_BASE + self.node_id, struct.pack("<BHBI", 0x80, index, sub, code))

    def _on_rpdo(self, cob_id: int, data) -> None:
        values = self.pdo.unpack_rpdo(cob_id, data)
        if values is None:
            self.counts["malformed"] += 1
            self._emcy(p.EMCY_PDO_LENGTH, p.ERR_COMMUNICATION)
            return
        self.counts["rpdo"] += 1
        if cob_id in self._pending:           # two in one cycle: the later one is the command
            self.counts["duplicate_rpdo"] += 1
        self._pending[cob_id] = values

    def tick(self, now_s: float) -> None:
        """Time passes without frames (serving a real bus): the SYNC watchdog of a realtime
        drive, and the heartbeat."""
        self._now = now_s
        last = self._last_sync_s
        if (self.clock == "realtime" and last is not None and self.logic.enabled
                and now_s - last > self._wd_cycles * self._period_s):
            # the force was held until the watchdog fired: the motor lives through that time
            period = self._period_s
            due = round((last + self._wd_cycles * period - self._sync_origin_s) / period)
            self._advance(max(0, due - self._periods_run))
            self._periods_run = max(due, self._periods_run)
            self.logic.fault(p.EMCY_SYNC_LOST, now_s)
            self._last_sync_s = None
        if self._consumed:
            self._watch_heartbeats(now_s)
            if self._wall_watch:
                for cob, timeout_s, silent_s in self._wall_silence(now_s):
                    self._lost_on_wall_clock(cob, timeout_s, silent_s)
        if self.clock == "realtime" and not self.logic.enabled:
            self._free_run(now_s)
        if self._hb_s:
            self._heartbeat(now_s)

    def _free_run(self, now_s: float) -> None:
        """Realtime, between SYNCs that do not come: a drive that is not enabled still has
        an axis that moves in wall time -- braking to rest in quick stop, coasting else."""
        if self._periods_run == 0 and self._last_sync_s is None:
            return                                          # never cycled: nothing moves yet
        period, plant, logic = self._period_s, self.plant, self.logic
        due = math.floor((now_s - self._sync_origin_s) / period)
        for _ in range(min(due - self._periods_run, round(1.0 / period))):   # at most 1 s per call
            if logic.state == p.QUICK_STOP_ACTIVE:
                logic.brake(plant.velocity_m_s)
            plant.advance(logic.applied_N, period)
        self._periods_run = max(due, self._periods_run)

    def serve(self, stop: threading.Event, tick_s: float = 0.002, *, wall_clock_consumer: bool = False) -> None:
        """Serve ``bus`` until ``stop`` is set (a thread, or ``motor-twin drive``); every
        frame is handled at the local monotonic time it was read. ``wall_clock_consumer``
        (a drive in a process of its own): in lockstep the heartbeat consumer watches this
        wall clock too (``_wall_silence``), since a master that died sends no SYNC and SYNC
        time then stands still for ever. A twin served from a thread of the master's own
        process dies with it, and shares its interpreter lock: a long hold of it would look
        like a silent master there."""
        serve_nodes([self], self.handle, stop, tick_s, wall_clock_consumer)

    # ------------------------------------------------------------------ the SYNC cycle

    def _advance(self, periods: int) -> None:
        """The motor lives ``periods`` cycle periods under the force the drive holds."""
        plant, force, period = self.plant, self.logic.applied_N, self._period_s
        for _ in range(periods):
            plant.advance(force, period)

    def _periods_since_last_sync(self, now: float) -> int:
        """How many cycle periods this SYNC moves the motor (see the module docstring)."""
        last, period = self._last_sync_s, self._period_s
        logic = self.logic
        # the watchdog guards a drive that was enabled at the last SYNC too (one enabled by SDO
        # since then was not waiting for SYNCs)
        enabled = logic.enabled and logic.enabled_at_sync
        if last is None:
            self._sync_origin_s, self._periods_run = now, 0          # the first SYNC
            return 0
        if self.clock == "lockstep":
            self._periods_run += 1
            return 1
        if not enabled and now - last > self._wd_cycles * period:
            self._sync_origin_s, self._periods_run = now, 0          # SYNC came back after a pause
            return 0
        # Whole cycle periods since the first SYNC: jitter in the arrival time (wall clock
        # over a websocket) is rounded away and never accumulates.
        due = round((now - self._sync_origin_s) / period)
        gap = due - self._periods_run
        self._periods_run = max(due, self._periods_run)
        if enabled and gap > self._wd_cycles:
            # SYNC stayed away longer than the watchdog (the master stalled, and nothing
            # called tick() meanwhile): the drive held the force until its watchdog fired,
            # then faulted, and the motor coasted for the rest of the gap.
            self._advance(self._wd_cycles)
            logic.fault(p.EMCY_SYNC_LOST, last + self._wd_cycles * period)
            return min(gap - self._wd_cycles, round(1.0 / period))    # coast at most 1 s
        return gap

    def _on_sync(self, now: float) -> None:
        if self._maps_dirty:
            self._compile_pdos()
        obj, plant, logic = self.obj, self.plant, self.logic
        self._advance(self._periods_since_last_sync(now))
        self._last_sync_s = now
        pending, self._pending = self._pending, {}
        logic.rpdo_watchdog(bool(pending), now)
        counts = self._sample_encoder()
        # force actual: what the drive held since the last SYNC (its limit applied)
        obj[K_TQ] = round(plant.clamp(logic.applied_N) * self._permille_per_N)
        if pending:                             # the RPDOs received since SYNC k-1 take effect
            rpdos = self.pdo.rpdos
            for cob_id, values in pending.items():
                obj.update(zip(rpdos[cob_id].keys, values))
            if self.pdo.rpdo_sets_config:
                self._settings_from_rpdo()
            logic.controlword(obj[K_CW], only_if_changed=True)
            logic.command_taken()
        logic.apply(counts, obj[K_TARGET] + obj[K_OFFSET], obj[K_TPOS], now, plant.velocity_m_s)
        obj[K_SW] = logic.end_of_sync()
        obj[K_ERR], obj[K_ERRREG] = logic.error_code, logic.error_register
        outbox = self.tpdo_outbox
        for tpdo in self.pdo.tpdos:
            frame = Frame(tpdo.cob_id, tpdo.pack(obj), now, self._pdo_fd)
            if outbox is None:
                self._send_msg(frame)
            else:
                outbox.append((tpdo.cob_id, frame, self))
        self.counts["tpdo"] += len(self.pdo.tpdos)

    def _sample_encoder(self) -> int:
        """Position and velocity actual (0x6064, 0x606C) from the plant now; the position."""
        plant = self.plant
        counts = plant.encoder_counts()
        if self.units_per_count != 1.0:     # a drive that counts position in finer units
            counts = round(counts * self.units_per_count)
        self.obj[K_POS] = counts            # out-of-range values are clamped when packed
        self.obj[K_VEL] = round(plant.velocity_m_s * self._inc_per_m)
        return counts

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

    def _emcy(self, code: int, register: int) -> None:
        self.counts["emcy"] += 1
        self.send(self.cob_emcy, struct.pack("<HB5x", code, register))

    def _heartbeat(self, now: float) -> None:
        period = self._hb_s
        due = self._next_heartbeat_s
        if due is None:
            self._next_heartbeat_s = now + period
        elif now >= due:
            self._next_heartbeat_s = due + period * max(1, math.ceil((now - due) / period))
            self.counts["heartbeat"] += 1
            self.send(self.cob_heartbeat, bytes([self.nmt_state]))

    # ------------------------------------------------------------------ frames out

    def send(self, can_id: int, data: bytes) -> None:
        self._send_msg(can.Message(arbitration_id=can_id, data=data, is_extended_id=False, timestamp=self._now))

    def _send_msg(self, msg) -> None:
        self.counts["sent"] += 1
        try:
            self.bus.send(msg)
        except can.CanError as exc:              # a lost transmit is not a crash; the master notices
            self.counts["tx_errors"] += 1
            if _bus_is_down(exc):                # ... but an interface that is down is the end of serving:
                self._bus_down = exc             # the kernel may report it to this send and never to a recv

    def stats(self) -> dict:
        return {"node_id": self.node_id, "clock": self.clock,
                "heartbeat_losses": [{"t_s": t, "node": n} for t, n in self.heartbeat_losses],
                "notices": list(self.notices),
                "nmt": p.NMT_NAMES.get(self.nmt_state, hex(self.nmt_state)),
                "state": self.state, "frames": dict(self.counts),
                "faults": [{"t_s": t, "emcy": f"0x{c:04X}", "text": txt} for t, c, txt in self.faults]}
