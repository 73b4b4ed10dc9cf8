"""Session values that become CiA 402 objects must fit the objects' data types.

The twin node and the master give the drive's objects the values of
drivers/protocol/drive_objects.py: a position limit in m becomes increments of the encoder
resolution (0x607D, INTEGER32), the rated force mN (0x6076, UNSIGNED32), the cycle period us
(0x1006, UNSIGNED32), ... A value the object's type cannot hold would pass the field's own
range check and then overflow in ``struct`` when the drive is configured (a traceback), or be
clamped silently. :func:`check_drive_objects` takes the same values at load and checks them
against the data types of the EDS that will be used: the twin's shipped
``drivers/twin/motor_twin.eds`` (the twin always runs it), and ``drive.eds`` when set (what the
master writes to). An object that an EDS does not have is not checked there: the master skips
it too (its writes of these objects are optional).

Of drivers/ it reads only the protocol package's tables and conversion (which import nothing
of the project); the EDS text it reads itself (configparser), so that loading a session does
not import canopen. A file it cannot read is left to the drive's own import, which names
``drive.eds``.
"""

from __future__ import annotations

import configparser
import functools
import math
import os
from importlib import resources
from typing import Callable, Iterator

from drivers.protocol import profile as p
from drivers.protocol.drive_objects import drive_objects
from motor_twin.config.errors import ConfigError
from motor_twin.config.safe_text import clip

# CiA 301 integer data types: index -> (name, lowest, highest)
INTEGER_TYPES = {
    0x0001: ("BOOLEAN", 0, 1),
    0x0002: ("INTEGER8", -2**7, 2**7 - 1),
    0x0003: ("INTEGER16", -2**15, 2**15 - 1),
    0x0004: ("INTEGER32", -2**31, 2**31 - 1),
    0x0005: ("UNSIGNED8", 0, 2**8 - 1),
    0x0006: ("UNSIGNED16", 0, 2**16 - 1),
    0x0007: ("UNSIGNED32", 0, 2**32 - 1),
    0x0010: ("INTEGER24", -2**23, 2**23 - 1),
    0x0012: ("INTEGER40", -2**39, 2**39 - 1),
    0x0013: ("INTEGER48", -2**47, 2**47 - 1),
    0x0014: ("INTEGER56", -2**55, 2**55 - 1),
    0x0015: ("INTEGER64", -2**63, 2**63 - 1),
    0x0016: ("UNSIGNED24", 0, 2**24 - 1),
    0x0018: ("UNSIGNED40", 0, 2**40 - 1),
    0x0019: ("UNSIGNED48", 0, 2**48 - 1),
    0x001A: ("UNSIGNED56", 0, 2**56 - 1),
    0x001B: ("UNSIGNED64", 0, 2**64 - 1),
}



@functools.lru_cache(maxsize=1)
def shipped_eds_path() -> str:
    """The twin's EDS, as drivers.protocol.eds.twin_eds_path() finds it (the installed package
    does not move while the process runs; the lookup is a cost on every session of a sweep)."""
    return str(resources.files("drivers.twin").joinpath("motor_twin.eds"))


@functools.lru_cache(maxsize=16)
def _types_cached(path: str, stamp: tuple) -> dict:
    try:
        with open(path, "rb") as fp:
            text = fp.read().decode("utf-8", errors="replace")
        parser = configparser.RawConfigParser(inline_comment_prefixes=(";",), strict=False)
        parser.read_string(text)
    except (OSError, configparser.Error, ValueError):
        return {}
    out = {}
    for section in parser.sections():
        name = section.upper()
        if len(name) == 4:
            key = (name, 0)
        elif len(name) > 7 and name[4:7] == "SUB":
            key = (name[:4], name[7:])
        else:
            continue
        try:
            index = int(key[0], 16)
            sub = int(key[1], 16) if isinstance(key[1], str) else 0
            data_type = int(parser.get(section, "DataType", fallback=""), 0)
        except ValueError:
            continue
        out[(index, sub)] = (data_type, parser.get(section, "ParameterName", fallback="").strip())
    return out


def eds_data_types(path: str) -> dict:
    """(index, subindex) -> (data type, parameter name) for every object of an EDS with a DataType."""
    try:
        st = os.stat(path)
    except OSError:
        return {}
    return _types_cached(path, (st.st_mtime_ns, st.st_size))


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _count(x: float) -> str:
    """An object value as the drive would hold it: an integer (10000000000, not 1e+10)."""
    return str(round(x)) if math.isfinite(x) and abs(x) < 1e21 else f"{x:.6g}"


def _values(s) -> Iterator[tuple[str, int, int, float, str, Callable[[int], str]]]:
    """(key, index, subindex, object value before rounding, what it is, how to fix it given the
    largest magnitude the object holds) for every session value the twin or the master
    writes into an object (drivers/protocol/drive_objects.py converts them), and for the
    force commands and reports, which reach the per mille of 0x6072."""
    res = s.encoder.resolution
    d = s.drive
    given = drive_objects(s)
    period_us = given[(p.CYCLE_PERIOD, 0)]
    yield ("rate_hz", p.CYCLE_PERIOD, 0, period_us,
           f"{_fmt(s.rate_hz)} Hz is a cycle period of {_count(period_us)} us",
           lambda top: f"rate_hz >= {_fmt(1e6 / top)} Hz")
    yield ("drive.watchdog_cycles", p.WATCHDOG_CYCLES, 0, given[(p.WATCHDOG_CYCLES, 0)],
           f"{d.watchdog_cycles} cycles", lambda top: f"at most {top}")
    rated_mN = given[(p.RATED_TORQUE, 0)]
    yield ("drive.rated_force", p.RATED_TORQUE, 0, rated_mN,
           f"{_fmt(d.twin_rated_force)} N is {_count(rated_mN)} mN",
           lambda top: f"at most {_fmt(top / 1000.0)} N")
    permille = given[(p.MAX_TORQUE, 0)]
    for index in (p.TARGET_TORQUE, p.TORQUE_ACTUAL, p.MAX_TORQUE):
        yield ("drive.rated_force", index, 0, permille,
               f"{_fmt(d.twin_rated_force)} N is too small for motor.force_limit {_fmt(s.motor.force_limit)} N: "
               f"{_count(permille)} per mille of rated",
               lambda top: f"drive.rated_force >= motor.force_limit / {_fmt(top / 1000.0)} "
                           f"= {_fmt(s.motor.force_limit * 1000.0 / top)} N")
    per_metre = given[(p.ENCODER_RESOLUTION, 1)]
    yield ("encoder.resolution", p.ENCODER_RESOLUTION, 1, per_metre,
           f"{_fmt(res)} m is {_count(per_metre)} increments per metre",
           lambda top: f"encoder.resolution >= {_fmt(1.0 / top)} m")
    fe = d.following_error_limit
    window = given[(p.FOLLOWING_ERROR_WINDOW, 0)]
    yield ("drive.following_error_limit", p.FOLLOWING_ERROR_WINDOW, 0, window,
           f"{_fmt(fe)} m at encoder.resolution {_fmt(res)} m is {_count(window)} increments",
           lambda top: f"at most {_fmt(top * res)} m, or encoder.resolution >= {_fmt(fe / top)} m")
    for sub, limit in zip((1, 2), d.position_limits):
        count = given[(p.SOFTWARE_POSITION_LIMIT, sub)]
        yield ("drive.position_limits", p.SOFTWARE_POSITION_LIMIT, sub, count,
               f"{_fmt(limit)} m at encoder.resolution {_fmt(res)} m is {_count(count)} increments",
               lambda top, limit=limit: f"limits within +-{_fmt(top * res)} m, or encoder.resolution "
                                        f">= {_fmt(abs(limit) / top)} m")


def check_drive_objects(session) -> None:
    """Raise ConfigError (naming the key, the object, its type and range) for a session value
    that the drive's object would not hold."""
    d = session.drive
    paths = []
    if d.kind == "twin" or not d.eds:
        paths.append(shipped_eds_path())
    if d.eds:
        paths.append(d.eds)
    for path in paths:
        types = eds_data_types(path)
        if not types:
            continue
        eds_name = f"drive.eds {clip(path)}" if path == d.eds else "the twin's motor_twin.eds"
        for key, index, sub, value, what, fix in _values(session):
            entry = types.get((index, sub))
            if entry is None or entry[0] not in INTEGER_TYPES:
                continue
            type_name, lo, hi = INTEGER_TYPES[entry[0]]
            if math.isfinite(value) and lo <= round(value) <= hi:
                continue
            obj = f"0x{index:04X}" + (f" sub {sub}" if sub else "") + (f" ({entry[1]})" if entry[1] else "")
            top = hi if value >= 0 else -lo
            raise ConfigError(f"{key}: {what}; object {obj} in {eds_name} is {type_name} "
                              f"[{lo}, {hi}]: allowed {fix(top)}")
