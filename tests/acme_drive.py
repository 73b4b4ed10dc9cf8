"""A second CiA 402 drive for the tests, unlike the twin the way real drives are unlike it.

The "Acme LD-250": node 5, its own identity, 250 N rated force, a 0.5 um encoder counted
in 0.1 um position units (0x60A8 = 0xF9010000; factor group 0x608F / 0x6091 / 0x6092:
5 units per increment), TPDO1 = statusword + position, TPDO2 = velocity + force actual,
RPDO1 = controlword + target force (no 0x607A: the master's own following-error check is
all there is), a 100 ms heartbeat. Served by the twin's node code with this dictionary and
a drive-side session (its motor and encoder); variants make the mistakes real drives and
their users make (static mapping, no cyclic synchronous torque, force actual not mapped,
target force in RPDO2).

``write_eds(path, **variant)`` writes the EDS; ``DRIVE`` are the drive side's settings,
``MASTER`` the master's for this drive (``drive.eds`` added by the caller).
``FixedMappingDrive`` is the drive whose mapping is fixed in its firmware while its EDS
(a generic one) marks the mapping objects rw: it refuses every mapping write.
"""

from __future__ import annotations

import configparser

from canopen.sdo import SdoAbortedError

from drivers.protocol import profile as p
from drivers.protocol.eds import twin_eds_path
from drivers.twin.node import TwinNode

VENDOR, PRODUCT, REVISION = 0x0000ACE1, 0x00000250, 0x00020003
NODE = 5
DRIVE = [f"drive.node_id={NODE}", "drive.rated_force=250", "encoder.resolution=5e-7",
         "drive.watchdog_cycles=20"]
MASTER = [f"drive.node_id={NODE}", "encoder.resolution=1e-7"]


def _set(eds, section, value):
    if not eds.has_section(section):
        eds.add_section(section)
    eds[section]["DefaultValue"] = value


def _array(eds, index: int, name: str, subs):
    sec = f"{index:04X}"
    eds[sec] = {"ParameterName": name, "ObjectType": "0x8", "SubNumber": str(len(subs) + 1)}
    eds[f"{sec}sub0"] = {"ParameterName": "Highest sub-index supported", "ObjectType": "0x7",
                         "DataType": "0x0005", "AccessType": "ro", "DefaultValue": str(len(subs)),
                         "PDOMapping": "0"}
    for i, (sub_name, value) in enumerate(subs, 1):
        eds[f"{sec}sub{i}"] = {"ParameterName": sub_name, "ObjectType": "0x7", "DataType": "0x0007",
                               "AccessType": "ro", "DefaultValue": str(value), "PDOMapping": "0"}
    objects = eds["OptionalObjects"]
    n = int(objects["SupportedObjects"]) + 1
    objects["SupportedObjects"] = str(n)
    objects[str(n)] = f"0x{index:04X}"


def _mapping(eds, kind_index: int, words):
    sec = f"{kind_index:04X}"
    _set(eds, f"{sec}sub0", str(len(words)))
    for i in range(1, 9):
        if eds.has_section(f"{sec}sub{i}"):
            _set(eds, f"{sec}sub{i}", f"0x{words[i - 1]:08X}" if i <= len(words) else "0x00000000")


def write_eds(path, *, static: bool = False, modes: int = 0x00000280, force_actual: bool = True,
              target_in_rpdo2: bool = False) -> str:
    eds = configparser.ConfigParser(interpolation=None)
    eds.optionxform = str                         # EDS keys are case-sensitive
    eds.read(twin_eds_path())
    info = eds["DeviceInfo"]
    info.update({"VendorName": "Acme Motion", "VendorNumber": f"0x{VENDOR:08X}", "ProductName": "Acme LD-250",
                 "ProductNumber": f"0x{PRODUCT:08X}", "RevisionNumber": f"0x{REVISION:08X}"})
    for sub, value in ((1, VENDOR), (2, PRODUCT), (3, REVISION), (4, 0x00001234)):
        _set(eds, f"1018sub{sub}", f"0x{value:08X}")
    _set(eds, "1017", "100")                                    # a heartbeat of its own
    _set(eds, "6076", "250000")
    _set(eds, "6502", f"0x{modes:08X}")                         # CSP (bit 7) and CST (bit 9)
    _set(eds, "60A8", "0xF9010000")                             # position in 0.1 um
    _set(eds, "608Fsub1", "2000")                               # increments per "revolution" (1 mm)
    _set(eds, "608Fsub2", "1")
    _array(eds, 0x6091, "Gear ratio", [("Motor revolutions", 1), ("Shaft revolutions", 1)])
    _array(eds, 0x6092, "Feed constant", [("Feed", 10000), ("Shaft revolutions", 1)])   # 1 mm in 0.1 um
    _mapping(eds, 0x1A00, [0x60410010, 0x60640020])
    _mapping(eds, 0x1A01, [0x606C0020] + ([0x60770010] if force_actual else []))
    _set(eds, "1801sub1", "$NODEID+0x280")                      # TPDO2 on
    if target_in_rpdo2:
        _mapping(eds, 0x1600, [0x60400010])
        for section, body in list(eds.items()):
            if section.startswith(("1400", "1600")) and section != "DEFAULT":
                eds[section.replace("1400", "1401", 1).replace("1600", "1601", 1)] = dict(body)
        _set(eds, "1401sub1", "$NODEID+0x300")
        eds["1401"]["ParameterName"] = "RPDO2 communication parameter"
        eds["1601"]["ParameterName"] = "RPDO2 mapping parameter"
        _mapping(eds, 0x1601, [0x60710010])
        objects = eds["OptionalObjects"]
        for index in (0x1401, 0x1601):
            n = int(objects["SupportedObjects"]) + 1
            objects["SupportedObjects"] = str(n)
            objects[str(n)] = f"0x{index:04X}"
    else:
        _mapping(eds, 0x1600, [0x60400010, 0x60710010])
    if static:                                                   # the mapping is fixed in firmware
        for section in eds.sections():
            if section.startswith(("1600sub", "1601sub", "1A00sub", "1A01sub")):
                eds[section]["AccessType"] = "ro"
    with open(path, "w") as f:
        eds.write(f, space_around_delimiters=False)
    return str(path)


READ_ONLY = 0x06010002           # SDO abort: attempt to write a read-only object


class FixedMappingDrive(TwinNode):
    """Refuses any write of a PDO mapping object (0x1600.., 0x1A00..) as read-only, whatever
    its EDS says; the communication objects (COB-ID, transmission type) stay writable."""

    def _check_pdo_write(self, index, subindex, value):
        if p.RPDO_MAP <= index < p.RPDO_MAP + 0x200 or p.TPDO_MAP <= index < p.TPDO_MAP + 0x200:
            raise SdoAbortedError(READ_ONLY)
        super()._check_pdo_write(index, subindex, value)
