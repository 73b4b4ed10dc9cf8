"""The twin's PDO engine: the mappings the master configured, compiled for the SYNC path.

Read from the live object dictionary (``get(index, subindex) -> int``) whenever the
mapping may have changed (NMT start, an SDO write to 0x1400-0x1BFF): one RPDO (RPDO1,
the command) unpacked with one precompiled ``struct``; up to two TPDOs sent on every
SYNC (transmission types 1-240) packed from the live objects with ``itemgetter``.
A value outside its mapped type is clamped into it, never a crash.
"""

from __future__ import annotations

import struct

from drivers.protocol import profile as p
from drivers.protocol.pdo import MappingError, picker, read_map

# what an RPDO carries each cycle; anything else it maps is a setting
RPDO_COMMANDS = ((p.CONTROLWORD, 0), (p.TARGET_TORQUE, 0), (p.TORQUE_OFFSET, 0), (p.TARGET_POSITION, 0))


def _int_range(bits: int, signed: bool) -> tuple[int, int]:
    return (-(1 << bits - 1), (1 << bits - 1) - 1) if signed else (0, (1 << bits) - 1)


class _Tpdo:
    __slots__ = ("struct", "keys", "pick", "ranges", "cob_id")

    def __init__(self, m):
        self.struct = m.struct()
        self.keys = m.keys
        self.pick = picker(m.keys)
        self.ranges = tuple(_int_range(e.bits, e.signed) for e in m.entries)
        self.cob_id = m.cob_id

    def pack(self, values: dict) -> bytes:
        try:
            return self.struct.pack(*self.pick(values))
        except struct.error:              # a value outside its type: clamp, never crash
            return self.struct.pack(*[max(lo, min(hi, int(values[k]))) for k, (lo, hi) in
                                      zip(self.keys, self.ranges)])


class PdoEngine:
    def __init__(self):
        self.rpdo_cob = -1            # no RPDO: nothing on the bus matches
        self.rpdo_dlc = 0
        self.rpdo_keys: tuple = ()
        self.tpdos: list[_Tpdo] = []
        self.follows_position = False     # 0x607A is in the RPDO
        self.rpdo_sets_config = False     # the RPDO also maps settings (0x6060, 0x6072, ...)
        self._rpdo_struct = None

    def compile(self, get, od) -> None:
        try:
            rpdo = read_map(get, od, "RPDO", 1)
        except MappingError:
            rpdo = None
        if rpdo is None or not rpdo.enabled:
            self.rpdo_cob, self.rpdo_dlc, self.rpdo_keys, self._rpdo_struct = -1, 0, (), None
        else:
            self.rpdo_cob, self.rpdo_dlc = rpdo.cob_id, rpdo.dlc
            self.rpdo_keys, self._rpdo_struct = rpdo.keys, rpdo.struct()
        self.follows_position = (p.TARGET_POSITION, 0) in self.rpdo_keys
        self.rpdo_sets_config = any(k not in RPDO_COMMANDS for k in self.rpdo_keys)
        self.tpdos = []
        for n in (1, 2):
            try:
                m = read_map(get, od, "TPDO", n)
            except MappingError:
                continue
            if m.enabled and 1 <= m.transmission <= 240:
                self.tpdos.append(_Tpdo(m))

    def unpack_rpdo(self, data) -> tuple | None:
        """The RPDO's values in mapping order, or None if the length is wrong."""
        if len(data) != self.rpdo_dlc:
            return None
        return self._rpdo_struct.unpack_from(data)
