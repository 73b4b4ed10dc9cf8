"""``--health STORE`` of run and compare: the store checked before the first session, and
the session's records (one per controller) appended after it, also after a fault or an
interrupt (each record says how its session ended)."""

from __future__ import annotations

import time

from motor_twin.cli.errors import OutputError, UsageError


def health_store_path(session, args) -> str:
    """``--health`` wins over ``health.store``; '' when no record is kept."""
    return getattr(args, "health", None) or session.health.store


def runs_in_process(session, args) -> bool:
    # the electrical motor runs in-process whatever the flags say (session_runs._run_one)
    return bool(args.in_process) or session.motor.model == "electrical"


def check_health_target(session, args) -> None:
    """Before any session: the store opens (a foreign or corrupt file is refused now, not
    after the run), and an in-process run has an axis name to key its records by."""
    path = health_store_path(session, args)
    if not path:
        return
    from motor_twin.health.store import shown

    h = session.health
    if runs_in_process(session, args) and h.temperature_object and h.temperature_C is None:
        raise UsageError(f"health.temperature_object {h.temperature_object}: an in-process run has no drive to "
                         f"read it from; run over the bus, or give health.temperature_C")
    if runs_in_process(session, args) and not session.health.axis:
        raise UsageError(f"--health {shown(path)}: an in-process run has no drive identity (0x1018) to key its "
                         f"record by; name the axis with --set health.axis=NAME (or health.axis in the session file)")
    from motor_twin.health.store import HealthStore

    HealthStore.create_or_open(path).close()


def append_health(session, args, results) -> str | None:
    """Append the records of this session's runs; the line to print (None: no store). A
    store that cannot take them is an OutputError (the runs themselves are fine)."""
    path = health_store_path(session, args)
    if not path:
        return None
    from motor_twin.health.record import identity_of
    from motor_twin.health.store import shown

    wall = time.time()
    records, notes = [], []
    for r in results:
        ident = None if runs_in_process(session, args) else identity_of(r.report)
        if ident is None and not session.health.axis:
            raise OutputError(f"health store {shown(path)}: the drive reported no 0x1018 identity and health.axis is "
                              f"not set: no record appended; set health.axis")
        axis, revision = ident if ident is not None else (session.health.axis, "")
        add_record(records, notes, session, r, axis, wall, axis_name=session.health.axis, revision=revision)
    if not records:
        return nothing_to_record(path)
    numbers = store_session(path, records)
    ended = records[0].ended
    what = ", ".join(f"{r.controller} #{n}" for r, n in zip(records, numbers))
    temp = records[0].temperature_C
    return "\n".join([f"health record appended to {shown(path)}: axis {records[0].axis}, {what}"
                      + ("" if temp is None or session.health.temperature_C is not None
                         else f", {temp:g} C from {session.health.temperature_object}")
                      + ("" if ended == "completed" else f" (ended: {ended.split(':')[0]})"), *notes])


def add_record(records: list, notes: list, session, run, axis: str, wall_s: float, **named) -> None:
    """Add the health record of one run to ``records`` (none for a controller without
    estimates) and, once per session, the line saying why it has no temperature to ``notes``."""
    from motor_twin.health.record import from_run

    temperature, note = session_temperature(session, run.report)
    if note and note not in notes:
        notes.append(note)
    rec = from_run(session, run, axis, temperature_C=temperature, wall_s=wall_s, **named)
    if rec is not None:
        records.append(rec)


def nothing_to_record(path: str) -> str:
    """The line of a session none of whose controllers has estimates (PID alone)."""
    from motor_twin.health.store import shown

    return f"health store {shown(path)}: nothing to record (no controller with estimates ran)"


def store_session(path: str, records: list) -> list[int]:
    """Append one session's records to the store at ``path`` (created if new); their
    numbers. A store that cannot take them is an OutputError: the runs are fine."""
    from motor_twin.health.store import HealthStore, StoreError

    try:
        with HealthStore.create_or_open(path) as store:
            return store.append_session(records)
    except StoreError as exc:
        raise OutputError(str(exc)) from None


def session_temperature(session, report: dict) -> tuple[float | None, str]:
    """The session's temperature in degrees C: ``health.temperature_C`` when given, else the
    drive object ``health.temperature_object`` the master read at the end of the run, times
    ``health.temperature_scale``; and a line saying why there is none when that object was
    named but not read (the record is kept, without a temperature)."""
    h = session.health
    if h.temperature_C is not None or not h.temperature_object:
        return h.temperature_C, ""
    index, sub = h.temperature_address
    key = f"0x{index:04X}:{sub}"
    read = (((report or {}).get("drive") or {}).get("objects_at_end") or {}).get(key)
    if isinstance(read, int) and not isinstance(read, bool):
        value = read * h.temperature_scale
        if -60.0 <= value <= 300.0:
            return value, ""
        return None, (f"health.temperature_object {key}: the drive holds {read}, x temperature_scale "
                      f"{h.temperature_scale:g} = {value:g} C, outside -60..300 C: no temperature recorded; "
                      f"check health.temperature_scale")
    why = read if isinstance(read, str) else "not read (the run did not reach the end over the bus)"
    return None, f"health.temperature_object {key}: {why}: no temperature recorded"
