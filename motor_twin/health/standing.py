"""Where one recorded session stands against its axis: the history its health record went
into (axis and controller), that record found by its final estimates, and each parameter's
state judged on the history up to that session, as ``motor-twin health`` would have said
right after it. ``motor-twin report`` puts it in the page of a run that had a store.

A store that cannot be read, or that holds no record of the run, is one line (``note``):
the report of the run is still written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from motor_twin.health.assess import Options, assess_history
from motor_twin.health.record import identity_of
from motor_twin.health.store import HealthStore, StoreError, shown

MATCH_REL = 1e-9             # a record is this run's when every final estimate agrees this closely


@dataclass
class Standing:
    store: str
    axis: str = ""
    controller: str = ""
    session: int | None = None        # the run's number in its history
    sessions: int = 0                 # the history's records now
    rows: list[tuple] = field(default_factory=list)   # (parameter, state, since, baseline, value, ci95, change %)
    note: str = ""                    # one line: why there is no table, or what to read beside it


def session_standing(store_path: str, axis_name: str, controller: str, summary: dict,
                     final: dict[str, float], by_name: bool = False) -> Standing:
    """The standing of the run whose recording holds ``summary`` (its end: how it ended, the
    drive's report with its 0x1018 identity) and ``final`` estimates. ``by_name``: the
    history is ``axis_name``'s whatever drive answered (an axis of a multi-axis run is kept
    under its name, in-process and over the bus alike)."""
    out = Standing(shown(store_path), controller=controller)
    ident = None if by_name else identity_of({"drive": (summary or {}).get("drive")})
    out.axis = ident[0] if ident is not None else axis_name
    if not out.axis:
        out.note = (f"health store {out.store}: the run has neither a drive identity (0x1018) nor a health.axis "
                    f"name, so no history to look in")
        return out
    try:
        with HealthStore.open_existing(store_path) as store:
            recs = store.records(out.axis, controller)
            marked = store.baseline_marks().get((out.axis, controller))
    except StoreError as exc:
        out.note = f"{exc}; the run's standing against its axis is not shown"
        return out
    out.sessions = len(recs)
    mine = [r for r in recs if _same_estimates(r, final)]
    if not mine:
        out.note = (f"health store {out.store}: no record of this run in the history of axis {out.axis}, "
                    f"controller {controller} ({len(recs)} records)")
        return out
    me = mine[-1]
    out.session = me.session
    upto = [r for r in recs if r.session <= me.session]
    hist = assess_history(upto, Options(), marked)
    values = {e.name: e for e in me.estimates}
    for p in hist.parameters:
        e = values.get(p.parameter)
        value = e.value if e is not None else None
        ci = 1.96 * e.se if e is not None and math.isfinite(e.se) else None
        change = (100.0 * (value - p.baseline) / abs(p.baseline)
                  if value is not None and p.baseline and e is not None and e.identified else None)
        out.rows.append((p.parameter, p.state, p.since_session, p.baseline, value, ci, change))
    notes = []
    for p in hist.parameters:             # what a state other than ok means, each said once
        line = f"{p.parameter}: {p.cause}" if p.state in ("drift", "step") else p.cause
        if p.state != "ok" and line not in notes:
            notes.append(line)
    lost = [e.name + (f" since {e.uninformed_since_s:.4g} s" if e.uninformed_since_s else " never informed")
            for e in me.estimates if e.informed is False]
    if lost:
        notes.append(f"not informed by data at the end of this session (the estimator's window): {', '.join(lost)}; "
                     f"those values are the ones held since")
    if me.ended != "completed":
        notes.append(f"the session ended {me.ended}: its estimates are no trend point")
    if me.session < len(recs):
        notes.append(f"{len(recs) - me.session} later session(s) in the store: motor-twin health {out.store} "
                     f"judges them")
    out.note = "; ".join(notes)
    return out


def _same_estimates(rec, final: dict[str, float]) -> bool:
    if not final or len(rec.estimates) != len(final):
        return False
    for e in rec.estimates:
        v = final.get(e.name)
        if v is None or not math.isclose(e.value, v, rel_tol=MATCH_REL, abs_tol=1e-15):
            return False
    return True
