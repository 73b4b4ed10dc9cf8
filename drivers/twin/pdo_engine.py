"""The twin's PDO engine: the mappings the master configured, compiled for the SYNC path.

Read from the live object dictionary (``get(index, subindex) -> int``) whenever the
mapping may have changed (NMT start, an SDO write to 0x1400-0x1BFF): every enabled RPDO
unpacked with one precompiled ``struct``; every TPDO sent on every SYNC (transmission
types 1-240) packed from the live objects with ``itemgetter``.
A value outside its mapped type is clamped into it, never a crash.
"""

from __future__ import annotations

import struct

from drivers.protocol import profile as p
from drivers.protocol.pdo import DUMMY_BITS, MappingError, count_maps, picker, read_map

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


class _Rpdo:
    __slots__ = ("struct", "keys", "dlc")

    def __init__(self, m):
        self.struct, self.keys, self.dlc = m.struct(), m.keys, m.dlc


class PdoEngine:
    def __init__(self):
        self.rpdos: dict[int, _Rpdo] = {}   # COB-ID -> enabled RPDO
        self.tpdos: list[_Tpdo] = []
        self.follows_position = False     # 0x607A is in an RPDO
        self.rpdo_sets_config = False     # an RPDO also maps settings (0x6060, 0x6072, ...)

    def compile(self, get, od) -> None:
        self.rpdos = {}
        for n in range(count_maps(od, "RPDO")):
            try:
                m = read_map(get, od, "RPDO", n + 1)
            except MappingError:
                continue
            if m.enabled:
                self.rpdos[m.cob_id] = _Rpdo(m)
        keys = [k for r in self.rpdos.values() for k in r.keys]
        self.follows_position = (p.TARGET_POSITION, 0) in keys
        # (a dummy entry covers another axis's part of a shared RPDO: nothing of this drive)
        self.rpdo_sets_config = any(k not in RPDO_COMMANDS and k[0] not in DUMMY_BITS for k in keys)
        self.tpdos = []
        for n in range(count_maps(od, "TPDO")):
            try:
                m = read_map(get, od, "TPDO", n + 1)
            except MappingError:
                continue
            if m.enabled and 1 <= m.transmission <= 240:
                self.tpdos.append(_Tpdo(m))

    def unpack_rpdo(self, cob_id: int, data) -> tuple | None:
        """The values of RPDO ``cob_id`` in mapping order, or None if the length is wrong."""
        r = self.rpdos[cob_id]
        if len(data) != r.dlc:
            return None
        return r.struct.unpack_from(data)
