"""``motor-twin sweep SWEEP.yaml [--set ...] [-o results.parquet] [--report sweep.html] [--cluster ADDR]
[--workers N]``."""

from __future__ import annotations

import sys
import textwrap

from motor_twin.cli.errors import UsageError
from motor_twin.telemetry.output_paths import output_path_problem, probe_output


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
    p.add_argument("--workers", type=_workers, metavar="N",
                   help="worker processes on this machine, without --cluster (default: the cores this "
                        "process may use; 1: every batch in this process)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.add_argument("--health", metavar="STORE",
                   help="append every run as a session record of the axis health.axis to this health store, "
                        "an SQLite file or a postgresql:// URL (default: health.store of the base session; "
                        "motor-twin health STORE reads it)")


def _workers(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of processes >= 1, got {text!r}")
    return n


def cmd_sweep(args) -> int:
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
    if args.cluster is not None and args.workers is not None:
        raise UsageError("--workers: the processes of a cluster are its workers'; give --workers without --cluster")
    sweep = load_sweep(args.sweep, args.overrides)
    health = _health_target(sweep, args)
    try:
        res = execute(sweep, args.output, cluster=args.cluster, progress=not args.no_progress,
                      record=health.record if health else None, on_rows=health.append if health else None,
                      workers=args.workers)
    finally:
        if health:
            health.close()
    table = res["table"]
    where = args.cluster or "this machine"
    print(f"{res['new']} runs done on {where}, {res['skipped']} already in {args.output}; "
          f"{table.num_rows} of {res['total']} in the table")
    for why, count in sorted(res.get("scalar", {}).items()):
        runs, them = ("1 run", "it") if count == 1 else (f"{count} runs", "them")
        print(f"{runs} in the scalar loop, one session at a time, as no compiled batch loop runs {them}:")
        print(textwrap.fill(why, 100, initial_indent="  ", subsequent_indent="  "))
    if health:
        print(health.line())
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


class _HealthTarget:
    """The store a sweep's runs go into, open for the whole sweep: one session record per
    run (its own transaction), appended as each batch's rows arrive."""

    def __init__(self, path: str, axis: str):
        from motor_twin.health.store import HealthStore, shown

        self.path, self.axis = shown(path), axis
        self.store = HealthStore.create_or_open(path)
        self.numbers: dict[str, list[int]] = {}

    @staticmethod
    def record(session, kind, output):
        from motor_twin.health.life import record_of_run

        return record_of_run(session, kind, output)

    def append(self, rows) -> None:
        for row in rows:
            rec = row.pop("record", None)
            if rec is None:
                continue
            (number,) = self.store.append_session([rec])
            self.numbers.setdefault(rec.controller, []).append(number)

    def line(self) -> str:
        if not self.numbers:
            return f"health store {self.path}: nothing to record (no run with estimates)"
        what = ", ".join(f"{c} #{min(n)}-{max(n)}" if len(n) > 1 else f"{c} #{n[0]}"
                         for c, n in sorted(self.numbers.items()))
        total = sum(len(n) for n in self.numbers.values())
        return f"{total} health records appended to {self.path}: axis {self.axis}, {what}"

    def close(self) -> None:
        self.store.close()


def _health_target(sweep, args) -> _HealthTarget | None:
    """``--health`` (else the base session's health.store): checked and opened before any
    run, so a foreign store or a missing axis name is refused at once (exit 2). With
    ``--cluster`` the records come back with their rows: only this process writes the store."""
    base = sweep.session({})
    path = args.health or base.health.store
    if not path:
        return None
    from motor_twin.health.store import shown   # only a sweep that records pays for the store's import

    if not base.health.axis or "health.axis" in sweep.keys:
        raise UsageError(f"--health {shown(path)}: a sweep's runs are in-process, with no drive identity (0x1018) to "
                         f"key their records by; name the axis with --set health.axis=NAME (one axis for the "
                         f"whole sweep, not a sweep axis)")
    return _HealthTarget(path, base.health.axis)
