"""``motor-twin inspect``: recordings read back: metadata, the recomputed metrics, exports."""

from __future__ import annotations

from pathlib import Path

from motor_twin.telemetry.axes_recording import axis_run_label, summary_lines
from motor_twin.cli.shared import _loop_line, _write_report, _writing, estimates_lines, format_table
from motor_twin.telemetry.incomplete import IncompleteOutputs


def cmd_inspect(args) -> int:
    from motor_twin.telemetry.recording import read_recording
    from motor_twin.telemetry.export import write_csv, write_parquet

    from motor_twin.telemetry.axes_recording import read_axes_all

    runs = [run for path in args.recordings for run in read_recording(path)]
    # per file, what its axes did together: none for a one-axis recording, one per controller of a compare
    together = {str(Path(path)): read_axes_all(path) for path in args.recordings}
    for run in runs:
        m = run.meta
        state = ("complete" if run.summary.get("completed")
                 else f"ended early ({run.summary.get('ended_by') or 'the session raised'})")
        who = run.label if run.label == m["controller"] else f"{run.label} ({m['controller']})"
        print(f"{run.source}: {who} at {m['rate_hz']:g} Hz, {run.count} cycles "
              f"({run.count / m['rate_hz']:g} s), trajectory {m['config']['trajectory']['kind']}, "
              f"{len(run.events)} events, {state}")
    several_files = len(args.recordings) > 1
    labels = [axis_run_label(r, together.get(r.source)) for r in runs]
    labels = [f"{Path(r.source).stem}:{label}" if several_files else label for r, label in zip(runs, labels)]
    reports = [r.report() for r in runs]
    print(format_table(reports, labels))
    for line in estimates_lines(reports, labels):
        print(line)
    for path, found in together.items():
        for axes in found:
            for line in summary_lines(axes.summary()):
                line = f"{axes.prefix.rstrip('/')}: {line}" if axes.prefix else line      # as compare printed it
                print(f"{Path(path).stem}: {line}" if several_files else line)
    for r, label in zip(reports, labels):
        print(_loop_line(r, label))
    incomplete = IncompleteOutputs()
    _write_report(args.report, reports[0] if len(reports) == 1 else {"runs": reports}, incomplete)
    if args.csv:
        _writing("csv", args.csv, lambda: write_csv(args.csv, runs), incomplete)
        print(f"signals written to {args.csv}")
    if args.parquet:
        _writing("parquet", args.parquet, lambda: write_parquet(args.parquet, runs), incomplete)
        print(f"signals written to {args.parquet}")
    return 0
