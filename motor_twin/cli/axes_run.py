"""``motor-twin run`` and ``compare`` on a session with several axes: every axis in one
lockstep loop, in-process, one row per axis, the contour error of an XY path and the skew of
a gantry (``compare``: the whole session once per controller, every axis under it)."""

from __future__ import annotations

import sys

from drivers.base import DriveFault
from motor_twin.cli.errors import UsageError
from motor_twin.cli.shared import _clock_line, _loop_line, _write_report, estimates_lines, format_table
from motor_twin.config import axis_sessions
from motor_twin.telemetry.incomplete import IncompleteOutputs
from motor_twin.telemetry.tables import within_columns

COMPARE_BUS_NOT_YET = ("axes: compare runs a session with several axes in-process only for now; add "
                       "--in-process (motor-twin run drives them over the bus)")


def check_axes_run(session, args, bus: bool = False) -> None:
    """Before anything runs: where a multi-axis session can run today (``bus``: over the bus
    too, one master driving every axis's node), and which of the one-axis outputs it does not
    give yet."""
    if not args.in_process and not bus:
        raise UsageError(COMPARE_BUS_NOT_YET)
    if args.in_process and getattr(args, "frames", None):
        raise UsageError("--frames needs the bus; drop --in-process")
    if getattr(args, "rerun", None) and any(m != "off" for m in args.rerun):
        raise UsageError("--rerun: a session with several axes is not streamed to Rerun yet; drop --rerun")
    if getattr(args, "health", None) or session.health.store:
        raise UsageError("health.store: a session with several axes keeps no health record yet; drop --health")
    if session.telemetry.rerun and any(m != "off" for m in session.telemetry.rerun):
        print("motor-twin: note: telemetry.rerun is not used by a session with several axes yet", file=sys.stderr)


def cmd_run_axes(session, args) -> int:
    from motor_twin.control.tuning import gain_warning
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    check_axes_run(session, args, bus=True)
    for name, one in zip((a.name for a in session.axes), axis_sessions(session)):
        message = gain_warning(one)
        if message:
            print(f"motor-twin: axis {name}: {message}", file=sys.stderr)
    incomplete = IncompleteOutputs()
    try:
        if args.in_process:
            result = run_axes(session, clock=make_clock(session.clock))
        else:
            from motor_twin.runtime.hil import run_axes_over_bus

            result = run_axes_over_bus(session, frames=args.frames, frames_time=getattr(args, "frames_time", "virtual"),
                                       incomplete=incomplete)
    except (DriveFault, KeyboardInterrupt) as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.report["duration_s"] > 0:
            print_axes(partial.report)
            print("\n".join(within_columns(_ended_text(partial.report["ended"]))))
            _write_report(args.report, partial.report, incomplete)
        raise
    print_axes(result.report)
    _write_report(args.report, result.report, incomplete)
    return 0


def cmd_compare_axes(session, args, kinds: list[str]) -> int:
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.clock import make_clock

    check_axes_run(session, args)
    incomplete = IncompleteOutputs()
    reports = []
    for kind in kinds:
        reports.append(run_axes(session, kind, clock=make_clock(session.clock)).report)
    rows = [(f"{name} ({kind})", r) for kind, rep in zip(kinds, reports) for name, r in rep["axes"].items()]
    print(format_table([r for _, r in rows], [label for label, _ in rows]))
    for line in estimates_lines([r for _, r in rows], [label for label, _ in rows]):
        print(line)
    for kind, rep in zip(kinds, reports):
        for line in summary_lines(rep):
            print(f"{kind}: {line}")
    _write_report(args.report, {"runs": [{"controller": k, **rep} for k, rep in zip(kinds, reports)]}, incomplete)
    return 0


def _ended_text(ended: str) -> str:
    if ended == "interrupted":
        return "run interrupted: the figures above cover the cycles up to it"
    return f"run ended in a drive fault ({ended[len('fault: '):]}): the figures above cover the cycles up to it"


def print_axes(report: dict) -> None:
    """The terminal table of a multi-axis run: a row per axis, then the contour error and
    the skew, then each axis's loop line."""
    names = list(report["axes"])
    reports = [report["axes"][n] for n in names]
    labels = [f"{n} ({r['controller']})" for n, r in zip(names, reports)]
    print(format_table(reports, labels))
    for line in estimates_lines(reports, labels):
        print(line)
    for line in summary_lines(report):
        print(line)
    for r, label in zip(reports, labels):
        print(_loop_line(r, label))
        if r.get("ended", "completed").startswith("stopped"):
            print(f"  axis {r['axis']} {r['ended']}")
    line = _clock_line(report)
    if line:
        print(line)


def summary_lines(report: dict) -> list[str]:
    """The lines of what the axes do together: the XY path's contour error, the gantry's skew."""
    out = []
    c = report.get("contour")
    if c:
        out.append(f"contour error ({c['axes'][0]}, {c['axes'][1]} on the {c['kind'].replace('_', ' ')}, "
                   f"{c['method']}): rms {c['rms_m'] * 1e6:.2f} um, max {c['max_m'] * 1e6:.2f} um")
    g = report.get("gantry")
    if g:
        out.append(f"gantry skew {g['axes'][0]} - {g['axes'][1]} (sync {g['sync']}): rms {g['rms_m'] * 1e6:.2f} um, "
                   f"max {g['max_m'] * 1e6:.2f} um")
    return out
