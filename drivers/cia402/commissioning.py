"""What the master reads from a drive before it drives it, and the checks that refuse a
drive it must not run: identity, drive modes, force and position scaling.

Every check reads the drive's own objects by SDO (``read(index, sub)``, returning None for
an object the drive does not have) and compares them with what the EDS and the session
say. A mismatch is a :class:`~drivers.base.DriveFault` whose one line names the object and
both values: a wrong drive, or a wrong scaling, moves an axis by the wrong amount.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from drivers.base import DriveFault
from drivers.protocol import profile as p

CIA402_PROFILE = 402           # device type 0x1000, low 16 bits
CST_BIT = 1 << 9               # 0x6502: cyclic synchronous torque supported
IDENTITY_FIELDS = ((1, "vendor id"), (2, "product code"), (3, "revision number"), (4, "serial number"))


@dataclass
class DriveFacts:
    """What the drive said about itself; the report carries it."""
    device_type: int = 0
    identity: dict = field(default_factory=dict)
    supported_modes: int | None = None
    rated_force_N: float = 0.0
    metres_per_unit: float | None = None       # of 0x6064 / 0x607A / 0x607D / 0x6065 (0x60A8)
    units_per_increment: float | None = None   # encoder increments to position units (0x608F/91/92)
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"device_type": f"0x{self.device_type:08X}",
                "identity": {k: f"0x{v:08X}" for k, v in self.identity.items()},
                "supported_modes": None if self.supported_modes is None else f"0x{self.supported_modes:08X}",
                "rated_force_N": self.rated_force_N, "metres_per_unit": self.metres_per_unit,
                "units_per_increment": self.units_per_increment, "notes": list(self.notes)}


def _eds_default(od, index: int, sub: int = 0):
    try:
        obj = od[index]
        var = obj[sub] if hasattr(obj, "subindices") else obj
    except KeyError:
        return None
    value = var.default
    return value if isinstance(value, int) else None


def check_identity(read, od, node: str, eds: str, facts: DriveFacts) -> None:
    """0x1000 and 0x1018 against the EDS: the drive on the bus is the one described."""
    facts.device_type = read(p.DEVICE_TYPE, 0)
    if facts.device_type is None:
        raise DriveFault(f"{node} has no device type 0x1000: not a CANopen device the master can use")
    if facts.device_type & 0xFFFF != CIA402_PROFILE:
        raise DriveFault(f"{node} device type 0x1000 = 0x{facts.device_type:08X}: profile "
                         f"{facts.device_type & 0xFFFF}, not CiA 402 (a drive)")
    want = _eds_default(od, p.DEVICE_TYPE)
    if want is not None and want != facts.device_type:
        raise DriveFault(f"{node} device type 0x1000 = 0x{facts.device_type:08X} but {eds} says 0x{want:08X}: "
                         f"another drive than the EDS describes (drive.eds, drive.node_id)")
    for sub, name in IDENTITY_FIELDS:
        got = read(p.IDENTITY, sub)
        if got is None:
            continue
        facts.identity[name] = got
        want = _eds_default(od, p.IDENTITY, sub)
        if sub < 4 and want and want != got:          # an EDS names a product, not one serial
            raise DriveFault(f"{node} {name} 0x1018:{sub} = 0x{got:08X} but {eds} says 0x{want:08X}: "
                             f"another drive than the EDS describes (drive.eds, drive.node_id)")


def check_modes(read, node: str, facts: DriveFacts) -> None:
    """0x6502 before 0x6060: the drive must have cyclic synchronous torque."""
    facts.supported_modes = read(p.SUPPORTED_MODES, 0)
    if facts.supported_modes is None:
        facts.notes.append("no 0x6502 (supported drive modes): cyclic synchronous torque not confirmed")
    elif not facts.supported_modes & CST_BIT:
        raise DriveFault(f"{node} does not support cyclic synchronous torque: 0x6502 = "
                         f"0x{facts.supported_modes:08X} (bit 9 clear); the master drives mode 10 only")


def check_rated_force(read, configured_N: float | None, node: str, facts: DriveFacts) -> None:
    """0x6076 (mN for a linear motor): the scale of every force command."""
    rated_mN = read(p.RATED_TORQUE, 0)
    if not rated_mN:
        raise DriveFault(f"{node} reports no rated force 0x6076 ({rated_mN}): force commands are per mille "
                         f"of it; the master cannot scale them")
    facts.rated_force_N = rated_mN * 1e-3
    if configured_N is not None and abs(facts.rated_force_N - configured_N) > 1e-6 * configured_N:
        raise DriveFault(f"{node} reports rated force 0x6076 = {facts.rated_force_N:g} N but drive.rated_force "
                         f"is {configured_N:g} N: force commands would be off by "
                         f"{facts.rated_force_N / configured_N:.3g} x; fix drive.rated_force or leave it out")


def check_scaling(read, resolution_m: float, node: str, facts: DriveFacts) -> None:
    """``encoder.resolution`` (metres per unit of 0x6064) against the drive's position unit
    0x60A8, where it has one; the factor group (0x608F / 0x6091 / 0x6092) gives how many
    position units one encoder increment is, reported."""
    unit = read(p.SI_UNIT_POSITION, 0)
    if unit:
        prefix = (unit >> 24) & 0xFF
        prefix = prefix - 256 if prefix > 127 else prefix
        if (unit >> 16) & 0xFF != 0x01:
            raise DriveFault(f"{node} position unit 0x60A8 = 0x{unit:08X} is not in metres (unit byte "
                             f"0x{(unit >> 16) & 0xFF:02X}); a linear axis reports metres")
        facts.metres_per_unit = 10.0 ** prefix
        if abs(facts.metres_per_unit - resolution_m) > 1e-9 * facts.metres_per_unit:
            raise DriveFault(f"{node} counts position 0x6064 in units of {facts.metres_per_unit:g} m (0x60A8 = "
                             f"0x{unit:08X}) but encoder.resolution is {resolution_m:g} m: the axis would move "
                             f"{resolution_m / facts.metres_per_unit:.3g} x the commanded distance; set "
                             f"encoder.resolution: {facts.metres_per_unit:g}")
    else:
        facts.notes.append("no position unit 0x60A8: encoder.resolution not checked against the drive")
    enc_inc, enc_rev = read(p.ENCODER_RESOLUTION, 1), read(p.ENCODER_RESOLUTION, 2)
    feed, feed_rev = read(p.FEED_CONSTANT, 1), read(p.FEED_CONSTANT, 2)
    if enc_inc and enc_rev and feed and feed_rev:
        motor_rev, shaft_rev = read(p.GEAR_RATIO, 1) or 1, read(p.GEAR_RATIO, 2) or 1
        facts.units_per_increment = p.units_per_increment(enc_inc, enc_rev, motor_rev, shaft_rev, feed, feed_rev)
