"""Shared helpers of the Rerun tests: a short session saved to .rrd, nested approx compare."""

from __future__ import annotations

import math

from motor_twin.config import load_session, parse_rerun_modes
from motor_twin.runtime.session import run_session


def short_session(*overrides):
    # 1.5 s at 2 kHz: long enough for every batch path (several sends), short for CI
    return load_session(None, ["duration_s=1.5", *overrides])


def record(path, session=None, kinds=("diarc",), drive_factory=None, extra_modes=(), **telemetry_kw):
    """Run ``kinds`` on ``session`` streaming into one recording at ``path``; returns the results."""
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    session = session or short_session()
    tel = RerunTelemetry(parse_rerun_modes([f"save={path}", *extra_modes]), list(kinds), **telemetry_kw)
    results = []
    try:
        for kind in kinds:
            drive = drive_factory(session) if drive_factory else None
            results.append(run_session(session, kind, label=kind, drive=drive,
                                       probe=drive,
                                       observers=[tel.streamer(label=kind)]))
    finally:
        tel.close()
    return results


def assert_same_report(a, b, path="report"):
    """Equal JSON-like structures, floats within 1e-9 relative (NaN equals NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same_report(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_report(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"
