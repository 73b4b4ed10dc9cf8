"""``motor-twin report``: one self-contained HTML page from recordings."""

from __future__ import annotations

from pathlib import Path

from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.output_paths import output_path_problem, probe_output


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
        report = write_report(args.recordings, args.output, args.png, command=command)
    except OSError as exc:              # the disk filled while writing: the machine's, exit 1
        raise OutputError(f"cannot write the report {args.output}: {exc.strerror or exc}") from None
    print(f"report of {len(report.runs)} run{'s' if len(report.runs) != 1 else ''} written to {args.output}")
    if args.png:
        print(f"plots written to {args.png}/ as PNG")
    return 0
