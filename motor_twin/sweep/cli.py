"""``motor-twin sweep SWEEP.yaml [--set ...] [-o results.parquet] [--report sweep.html] [--cluster ADDR]``."""

from __future__ import annotations

import sys

from motor_twin.output_paths import output_path_problem, probe_output


def add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help="many sessions over grids and seeded random samples of any config "
                                     "key, into one Parquet table (batch engine; Dask with --cluster)")
    p.add_argument("sweep", metavar="SWEEP.yaml", help="base session, samples, seed and axes")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the base session (as for run); repeatable")
    p.add_argument("-o", "--output", default="sweep.parquet", metavar="OUT.parquet",
                   help="results, one row per run (default %(default)s); a rerun skips the runs it holds")
    p.add_argument("--report", metavar="OUT.html", help="self-contained HTML: summary, heat map, worst cases")
    p.add_argument("--cluster", metavar="tcp://HOST:8786",
                   help="send the batches to this Dask scheduler (default: run them here, on every core)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")


def cmd_sweep(args) -> int:
    from motor_twin.cli import UsageError
    from motor_twin.sweep.runner import execute
    from motor_twin.sweep.spec import load_sweep
    from motor_twin.sweep.summary import format_summary, html_report, summarize

    for flag, path in (("-o", args.output), ("--report", args.report)):
        problem = path and output_path_problem(path)
        if problem:
            raise UsageError(f"{flag} {path}: {problem}")
    if not args.output.endswith(".parquet"):
        raise UsageError(f"-o {args.output}: the results file must end in .parquet")
    for flag, path in (("-o", args.output), ("--report", args.report)):
        if path:
            probe_output(path, f"{flag} {path}")
    if args.cluster is not None and not args.cluster.startswith(("tcp://", "tls://", "inproc://")):
        raise UsageError(f"--cluster {args.cluster}: expected a scheduler address such as tcp://HOST:8786")
    sweep = load_sweep(args.sweep, args.overrides)
    res = execute(sweep, args.output, cluster=args.cluster, progress=not args.no_progress)
    table = res["table"]
    where = args.cluster or "this machine"
    print(f"{res['new']} runs done on {where}, {res['skipped']} already in {args.output}; "
          f"{table.num_rows} of {res['total']} in the table")
    if table.num_rows:
        s = summarize(table, sweep.keys, sweep.metric)
        print(format_summary(s))
        if args.report:
            with open(args.report, "w", encoding="utf-8") as fh:
                fh.write(html_report(table, sweep, s))
            print(f"report written to {args.report}")
    if res["interrupted"]:
        print(f"motor-twin: interrupted: {table.num_rows} of {res['total']} runs kept in {args.output}; "
              f"run the same command again to finish", file=sys.stderr)
        return 130
    return 0
