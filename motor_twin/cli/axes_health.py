"""``--health STORE`` of a multi-axis run: one record per axis, each keyed by its own
identity, so every axis of the stage keeps its own history (baseline, detectors) in the
store. The key is the axis's name, after ``health.axis`` when it is set (``stage7/x``),
in-process (no drive identity, 0x1018, to key it by) and over the bus alike (a stage's axis
keeps its history whichever of its drives answers); the record names the axis's node.
"""

from __future__ import annotations

import time

from motor_twin.cli.errors import UsageError
from motor_twin.cli.health_record import add_record, health_store_path, nothing_to_record, store_session
from motor_twin.config import axis_sessions


def axis_identity(session, name: str) -> str:
    """The key of one axis's history in the store."""
    return axis_key(session.health.axis, name)


def axis_key(base: str, name: str) -> str:
    """``health.axis`` (the stage, when set) and the axis's name: ``stage7/x``, or ``x``."""
    return f"{base}/{name}" if base else name


def check_axes_health(session, args) -> None:
    """Before the run: the store opens (a foreign or corrupt file is refused now) and the
    session's temperature can be known in-process."""
    path = health_store_path(session, args)
    if not path:
        return
    h = session.health
    if args.in_process and h.temperature_object and h.temperature_C is None:
        raise UsageError(f"health.temperature_object {h.temperature_object}: an in-process run has no drive to "
                         f"read it from; give health.temperature_C")
    from motor_twin.health.store import HealthStore

    HealthStore.create_or_open(path).close()


def append_axes_health(session, args, result) -> str | None:
    """Append one record per axis with estimates (PID has none); the line to print (None:
    no store). A store that cannot take them is an OutputError (the runs are fine)."""
    path = health_store_path(session, args)
    if not path:
        return None
    from motor_twin.health.store import shown

    wall = time.time()
    records, notes = [], []
    for name, one, run in zip(result.names, axis_sessions(session), result.results):
        if run.report is None:
            continue
        add_record(records, notes, one, run, axis_identity(session, name), wall,
                   axis_name=f"{name} (node {one.drive.node_id})")
    if not records:
        return nothing_to_record(path)
    numbers = store_session(path, records)
    what = ", ".join(f"axis {r.axis} {r.controller} #{n}" for r, n in zip(records, numbers))
    ended = records[0].ended
    return "\n".join([f"health records appended to {shown(path)}: {what}"
                      + ("" if ended == "completed" else f" (ended: {ended.split(':')[0]})"), *notes])
