"""``motor-twin report``: one self-contained HTML page from recordings."""

from __future__ import annotations

import math
from pathlib import Path

from motor_twin.cli.axes_health import axis_key
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.telemetry.schema import AXES
from motor_twin.telemetry.output_paths import output_path_problem, probe_output


def cmd_report(args) -> int:
    from motor_twin.telemetry.report_html import write_report

    for flag, path in (("-o", args.output), ("--png", args.png)):
        problem = path and output_path_problem(path)
        if problem:
            raise UsageError(f"{flag} {path}: {problem}")
    if args.png and Path(args.png).exists() and not Path(args.png).is_dir():
        raise UsageError(f"--png {args.png}: not a directory")
    probe_output(args.output, f"-o {args.output}")
    if args.png:
        probe_output(args.png, f"--png {args.png}", directory=True)
    command = "motor-twin report " + " ".join(args.recordings)
    try:
        report = write_report(args.recordings, args.output, args.png, command=command, standing=run_standing)
    except OSError as exc:              # the disk filled while writing: the machine's, exit 1
        raise OutputError(f"cannot write the report {args.output}: {exc.strerror or exc}") from None
    print(f"report of {len(report.runs)} run{'s' if len(report.runs) != 1 else ''} written to {args.output}")
    if args.png:
        print(f"plots written to {args.png}/ as PNG")
    return 0


def run_standing(run, report: dict):
    """Where the run's session stands against its axis, for a run whose session named a
    health store (``--health`` / ``health.store``): (title, header, rows, note); None without
    a store. A store that cannot be read is the note, never a failed report."""
    health = (run.meta.get("config") or {}).get("health") or {}
    store = health.get("store") or ""
    params = (report or {}).get("parameters") or {}
    if not store or not params.get("names"):
        return None
    from motor_twin.health.standing import session_standing

    final = {n: float(v) for n, v in zip(params["names"], params["final"])}
    axis = health.get("axis") or ""
    parts = run.label.split("/")         # axes/NAME, or KIND/axes/NAME in a compare recording
    by_name = len(parts) >= 2 and parts[-2] == AXES   # an axis of a multi-axis run: its history by name
    if by_name:
        axis = axis_key(axis, parts[-1])
    st = session_standing(store, axis, run.meta.get("controller", ""), run.summary, final, by_name=by_name)
    if st.session is None:
        return f"health store {st.store}", [], [], st.note
    header = ["parameter", "state", "since", "baseline", "this session", "+-95 %", "change %"]
    rows = [[name, state, "-" if since is None else str(since), _num(base), _num(value), _num(ci, 2),
             _num(change, 3)] for name, state, since, base, value, ci, change in st.rows]
    return f"axis {st.axis}, session {st.session} of {st.sessions} in {st.store}", header, rows, st.note


def _num(x, digits: int = 4) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"
