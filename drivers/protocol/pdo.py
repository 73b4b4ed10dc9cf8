"""PDO mappings: one definition, read from the object dictionary, used by master and twin.

A mapping parameter entry (0x1600+n / 0x1A00+n, CiA 301) is a 32-bit word
``index << 16 | subindex << 8 | bit length``; the communication parameter (0x1400+n /
0x1800+n) holds the COB-ID (bit 31 set = PDO disabled) and the transmission type (1 = on
every SYNC). The cyclic path packs and unpacks whole frames with one precompiled
``struct.Struct`` per PDO: that is what holds 2 kHz in Python.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from drivers.protocol.profile import RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP

COB_DISABLED = 0x80000000
_FORMATS = {(8, True): "b", (8, False): "B", (16, True): "h", (16, False): "H",
            (32, True): "i", (32, False): "I"}
_SIGNED_TYPES = {0x02, 0x03, 0x04}     # INTEGER8/16/32 (CiA 301 data types)
# CiA 301 dummy mapping: an entry naming a data type (UNSIGNED8/16/32) fills that many bits of
# the frame that this node ignores, where a device's dictionary allows it ([DummyUsage] in its EDS)
DUMMY_BITS = {0x0005: 8, 0x0006: 16, 0x0007: 32}
# the longest mapping any frame carries (a CAN FD frame); a classical frame carries 8 bytes,
# which the node that sends or takes the PDO holds it to
MAX_PDO_BITS = 512
# the data lengths a CAN FD frame can have (ISO 11898-1): beyond 8 bytes, these only
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class MappingError(ValueError):
    """A mapping entry that cannot be used; ``abort_code`` is the CiA 301 SDO abort code."""

    def __init__(self, message: str, abort_code: int):
        super().__init__(message)
        self.abort_code = abort_code


@dataclass(frozen=True)
class PdoEntry:
    index: int
    subindex: int
    bits: int
    signed: bool

    @property
    def key(self) -> tuple[int, int]:
        return (self.index, self.subindex)

    @property
    def dummy(self) -> bool:
        return self.index in DUMMY_BITS

    @property
    def word(self) -> int:
        return self.index << 16 | self.subindex << 8 | self.bits


@dataclass(frozen=True)
class PdoMap:
    name: str                     # "RPDO1", "TPDO2", ...
    comm_index: int
    map_index: int
    cob_id: int                   # without the disable bit
    enabled: bool
    transmission: int
    entries: tuple[PdoEntry, ...]

    @property
    def dlc(self) -> int:
        return sum(e.bits for e in self.entries) // 8

    @property
    def keys(self) -> tuple[tuple[int, int], ...]:
        return tuple(e.key for e in self.entries)

    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_FORMATS[(e.bits, e.signed)] for e in self.entries))


def picker(keys):
    """``pick(values)``: the tuple ``(values[k] for k in keys)``, in one C call
    (``operator.itemgetter``), for packing a PDO from a dict or a tuple of values."""
    from operator import itemgetter

    if not keys:                       # a PDO enabled with nothing mapped: an empty frame
        return lambda values: ()
    if len(keys) == 1:
        (key,) = keys
        return lambda values: (values[key],)
    return itemgetter(*keys)


def entry_from_word(word: int, od) -> PdoEntry:
    """Decode and check one mapping word against the object dictionary ``od``."""
    index, subindex, bits = word >> 16, (word >> 8) & 0xFF, word & 0xFF
    if index in DUMMY_BITS and subindex == 0 and index in od:
        if bits != DUMMY_BITS[index]:
            raise MappingError(f"dummy 0x{index:04X} is {DUMMY_BITS[index]} bits, mapping says {bits}", 0x06040041)
        return PdoEntry(index, 0, bits, False)
    try:
        obj = od[index]
        var = obj if subindex == 0 and not hasattr(obj, "subindices") else obj[subindex]
    except KeyError:
        raise MappingError(f"0x{index:04X}:{subindex} is not in the object dictionary", 0x06020000) from None
    if not getattr(var, "pdo_mappable", False):
        raise MappingError(f"0x{index:04X}:{subindex} cannot be mapped", 0x06040041)
    if bits != len(var) or (bits, var.data_type in _SIGNED_TYPES) not in _FORMATS:
        raise MappingError(f"0x{index:04X}:{subindex} is {len(var)} bits, mapping says {bits}", 0x06040041)
    return PdoEntry(index, subindex, bits, var.data_type in _SIGNED_TYPES)


def read_map(get, od, kind: str, number: int) -> PdoMap:
    """The mapping of RPDO/TPDO ``number`` (1-based) from ``get(index, subindex) -> int``."""
    comm = (RPDO_COMM if kind == "RPDO" else TPDO_COMM) + number - 1
    mapping = (RPDO_MAP if kind == "RPDO" else TPDO_MAP) + number - 1
    cob = get(comm, 1)
    count = get(mapping, 0)
    entries = tuple(entry_from_word(get(mapping, i), od) for i in range(1, count + 1))
    if sum(e.bits for e in entries) > MAX_PDO_BITS:
        raise MappingError(f"{kind}{number}: mapping longer than 64 bytes", 0x06040042)
    return PdoMap(f"{kind}{number}", comm, mapping, cob & 0x7FF, not cob & COB_DISABLED,
                  get(comm, 2), entries)


def od_default(od):
    """``get`` for :func:`read_map` reading the EDS default values."""
    def get(index, subindex):
        obj = od[index]
        return (obj if not hasattr(obj, "subindices") else obj[subindex]).default
    return get


def count_maps(od, kind: str) -> int:
    base = RPDO_COMM if kind == "RPDO" else TPDO_COMM
    return sum(1 for n in range(512) if base + n in od)


def default_maps(od, kind: str) -> list[PdoMap]:
    """Every RPDO or TPDO the EDS describes, with its default mapping (enabled or not)."""
    get = od_default(od)
    return [read_map(get, od, kind, n + 1) for n in range(count_maps(od, kind))]
