"""Two health records field by field: what a test of "the same record" compares."""

from __future__ import annotations

import dataclasses
import math

# set by the store (the session number) or by the clock (the end of the session)
NOT_COMPARED = ("session", "wall_s")


def _differs(a, b, rel: float) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a != b or type(a) is not type(b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if math.isnan(a) or math.isnan(b):
            return not (math.isnan(a) and math.isnan(b))
        return abs(a - b) > rel * max(abs(a), abs(b))
    return a != b


def record_differences(a, b, rel: float = 1e-12) -> list[str]:
    """Every field (and every estimate's field, by parameter name) where records a and b
    differ: floats beyond ``rel`` (NaN only equals NaN), anything else when not equal."""
    bad = []
    for f in dataclasses.fields(a):
        if f.name in NOT_COMPARED or f.name == "estimates":
            continue
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if _differs(va, vb, rel):
            bad.append(f"{f.name}: {va!r} vs {vb!r}")
    ea, eb = {e.name: e for e in a.estimates}, {e.name: e for e in b.estimates}
    if list(ea) != list(eb):
        bad.append(f"estimates: {list(ea)} vs {list(eb)}")
    for name in ea.keys() & eb.keys():
        for f in dataclasses.fields(ea[name]):
            va, vb = getattr(ea[name], f.name), getattr(eb[name], f.name)
            if _differs(va, vb, rel):
                bad.append(f"{name}.{f.name}: {va!r} vs {vb!r}")
    return bad


def record_of_day_differences(stored, session, kind, result, rel: float = 1e-12) -> list[str]:
    """``record_differences`` between a stored record of a simulated life and the record
    its day's scalar run ``result`` gives (the life's axis and that day's temperature)."""
    from motor_twin.health.life import record_of

    ref = record_of(session, kind, ("scalar", result), stored.axis, stored.temperature_C, 0, None)
    return record_differences(stored, ref, rel)
