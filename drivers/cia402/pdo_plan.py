"""Which PDOs carry what the master needs, on any drive: its own mapping, or one written for it.

The master needs, every cycle, from the drive: statusword 0x6041, position actual 0x6064
and force actual 0x6077 (the estimator must see the force the drive applied); and to the
drive: controlword 0x6040 and target force 0x6071, with target position 0x607A (the
drive's following-error monitor) and force offset 0x60B2 where the drive maps them.

- ``write`` (``drive.pdo: write``): the needed objects packed first-fit into the drive's
  own PDOs (as many as needed, 8 bytes each, the COB-IDs its EDS gives), every other PDO
  disabled; written by the CiA 301 procedure.
- ``keep`` (``drive.pdo: keep``, and any drive whose EDS marks the mapping read-only): the
  mapping the drive has now, read by SDO, used as it is. A drive that refuses the mapping
  writes of ``write`` as a fixed mapping does (many EDS files are generic and mark it
  writable) is kept the same way, read back after the refusal.

Either way the plan is checked before anything runs: a needed object no enabled PDO
carries, an RPDO object the master would not fill, or a TPDO that is not sent on every
SYNC is a :class:`PlanError` naming the PDO and the object. A signal stuck at zero or a
command never sent is never run with.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.protocol import profile as p
from drivers.protocol.pdo import DUMMY_BITS, FD_LENGTHS, PdoEntry, PdoMap, count_maps, entry_from_word, od_default, read_map

NEEDED_TPDO = ((p.STATUSWORD, "statusword"), (p.POSITION_ACTUAL, "position actual"),
               (p.TORQUE_ACTUAL, "force actual"))
NEEDED_RPDO = ((p.CONTROLWORD, "controlword"), (p.TARGET_TORQUE, "target force"))
OPTIONAL_RPDO = ((p.TARGET_POSITION, "target position"),)
RPDO_SLOTS = {p.CONTROLWORD: 0, p.TARGET_TORQUE: 1, p.TARGET_POSITION: 2, p.TORQUE_OFFSET: 3}
RPDO_SLOTS.update({index: 3 for index in DUMMY_BITS})      # a dummy entry: zero (another axis's bytes)
# what each axis puts in an RPDO it shares with other axes: controlword and target force
SHARED_RPDO_BYTES = 4
READ_ONLY = 0x06010002          # SDO abort: attempt to write a read-only object


class PlanError(ValueError):
    """A mapping the master cannot run with; the message names the PDO and the object."""


@dataclass(frozen=True)
class Plan:
    rpdos: tuple[PdoMap, ...]      # enabled RPDOs, each carrying only objects the master fills
    tpdos: tuple[PdoMap, ...]      # enabled TPDOs, all sent on every SYNC
    mode: str                      # "write" or "keep"
    note: str = ""                 # why the mode is not the one asked for, if it is not


def mapping_is_read_only(od, kind: str) -> bool:
    """The EDS says the drive's mapping cannot be changed (a static-mapping drive)."""
    base = p.RPDO_MAP if kind == "RPDO" else p.TPDO_MAP
    for n in range(count_maps(od, kind)):
        try:
            sub = od[base + n][0]
        except KeyError:
            continue
        if "w" not in sub.access_type:
            return True
    return False


def _entry(od, index: int) -> PdoEntry:
    obj = od[index]
    var = obj[0] if hasattr(obj, "subindices") else obj
    return entry_from_word(index << 16 | len(var), od)


def packed(od, kind: str) -> list[PdoMap]:
    """``write``: the master's objects packed first-fit into the drive's PDOs of ``kind``."""
    wanted = [i for i, _ in (NEEDED_TPDO if kind == "TPDO" else NEEDED_RPDO + OPTIONAL_RPDO)]
    wanted = [i for i in wanted if i in od]          # a needed one it lacks: check() names it
    defaults = [m for m in _maps(od_default(od), od, kind)]
    bins: list[list[PdoEntry]] = [[] for _ in defaults]
    for index in wanted:
        e = _entry(od, index)
        for b in bins:
            if sum(x.bits for x in b) + e.bits <= 64:
                b.append(e)
                break
        else:
            raise PlanError(f"the drive's {len(defaults)} {kind}s cannot carry "
                            f"{', '.join(f'0x{i:04X}' for i in wanted)} (8 bytes each)")
    return [PdoMap(m.name, m.comm_index, m.map_index, m.cob_id, bool(b), 1, tuple(b))
            for m, b in zip(defaults, bins)]


def shared_rpdo_length(axes: int) -> int:
    """Bytes of the RPDO ``axes`` axes share: 4 each, up to the next length a CAN FD frame has."""
    need = SHARED_RPDO_BYTES * axes
    return next(n for n in FD_LENGTHS if n >= need) if need <= FD_LENGTHS[-1] else need


def shared(od, position: int, axes: int, cob_id: int) -> list[PdoMap]:
    """``write`` with several axes' targets in one RPDO on the shared COB-ID ``cob_id`` (as
    some drives take two axes' setpoints in one frame): this drive's first RPDO maps the whole
    frame -- a dummy entry over each other axis's 4 bytes, its own controlword and target force
    at ``position`` (0-based) -- and its other RPDOs are disabled. The drive's following-error
    monitor then has no target position; the master keeps its own check."""
    if p.CONTROLWORD not in od or p.TARGET_TORQUE not in od:
        return packed(od, "RPDO")                     # check() names what the drive lacks
    if 0x0007 not in od:
        raise PlanError("several axes' targets in one RPDO need a drive that allows dummy mapping "
                        "(UNSIGNED32, [DummyUsage] Dummy0007=1 in its EDS)")
    gap = PdoEntry(0x0007, 0, 32, False)
    length = shared_rpdo_length(axes)                 # beyond 8 bytes: the next CAN FD length
    entries = (gap,) * position + (_entry(od, p.CONTROLWORD), _entry(od, p.TARGET_TORQUE)) \
        + (gap,) * (length // SHARED_RPDO_BYTES - position - 1)
    defaults = _maps(od_default(od), od, "RPDO")
    first = defaults[0]
    return [PdoMap(first.name, first.comm_index, first.map_index, cob_id, True, 1, entries)] + [
        PdoMap(m.name, m.comm_index, m.map_index, m.cob_id, False, 1, ()) for m in defaults[1:]]


def _maps(get, od, kind: str) -> list[PdoMap]:
    return [read_map(get, od, kind, n + 1) for n in range(count_maps(od, kind))]


def read_from_drive(sdo_read, od, kind: str) -> list[PdoMap]:
    """``keep``: the drive's mapping as it is now, read by SDO (``sdo_read(index, sub)``)."""
    return _maps(sdo_read, od, kind)


def check(rpdos, tpdos, mode: str, note: str = "", fixed: str = "") -> Plan:
    """The plan the master runs with, or a PlanError naming what is missing. ``fixed``: why
    the mapping cannot be changed, when it cannot (the EDS, or the drive's own refusal)."""
    rpdos = [m for m in rpdos if m.enabled]
    tpdos = [m for m in tpdos if m.enabled]
    for m in tpdos:
        if m.entries and not 1 <= m.transmission <= 240:
            raise PlanError(f"{m.name} (COB-ID 0x{m.cob_id:03X}) has transmission type {m.transmission}: "
                            f"the master needs it on every SYNC (type 1)")
    carried = {e.index for m in tpdos for e in m.entries}
    if note and not fixed:
        fixed = "its mapping is fixed (read-only in its EDS)"
    remedy = (f"{fixed}: only the drive's own tool can change it" if fixed
              else "map it: drive.pdo: write" if mode == "keep" else "its EDS must allow it")
    for index, name in NEEDED_TPDO:
        if index not in carried:
            raise PlanError(f"no enabled TPDO carries 0x{index:04X} {name}"
                            + (" (the estimator would read 0 for the force applied)" if index == p.TORQUE_ACTUAL
                               else "") + f"; {remedy}")
    for m in rpdos:
        foreign = [f"0x{e.index:04X}" for e in m.entries if e.index not in RPDO_SLOTS]
        if foreign:
            raise PlanError(f"{m.name} (COB-ID 0x{m.cob_id:03X}) maps {', '.join(foreign)}, which the master "
                            f"does not fill: it would send them as 0; "
                            + (f"{fixed}: only the drive's own tool can change it" if fixed
                               else "remap it or use drive.pdo: write"))
    sent = {e.index for m in rpdos for e in m.entries}
    for index, name in NEEDED_RPDO:
        if index not in sent:
            raise PlanError(f"no enabled RPDO carries 0x{index:04X} {name}: the drive would never get it"
                            + (f"; {fixed}" if fixed else ""))
    return Plan(tuple(m for m in rpdos if m.entries), tuple(tpdos), mode, note)
