"""The ``motor-twin`` command: parse, load the config, call a session. Nothing else."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from motor_twin.config import ConfigError, describe, load_session
from motor_twin.control.trajectory import TrajectoryError
from motor_twin.control.tuning import gain_warning
from motor_twin.runtime.session import default_trajectory, run_session

EXIT_BAD_INPUT = 2
CONTROLLER_KINDS = ("diarc", "iarc", "darc", "pid")


class UsageError(Exception):
    """Bad command-line input: one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, like every other bad input
        raise UsageError(message)


def _session_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", nargs="?", help="session YAML (default: the built-in default session)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key by its dotted name, value read as YAML "
                        "(e.g. --set motor.mass=3.0); repeatable")
    p.add_argument("--report", metavar="OUT.json", help="write the report as JSON")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="motor-twin", description=__doc__.split(":")[0] + ": a linear-motor drive "
                     "twin with Yao's DIARC controller.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run one drive session")
    _session_args(run)
    run.add_argument("--controller", choices=CONTROLLER_KINDS, help="shorthand for --set controller.kind=...")
    cmp_ = sub.add_parser("compare", help="run the same scenario under several controllers")
    _session_args(cmp_)
    cmp_.add_argument("--controllers", default=",".join(CONTROLLER_KINDS),
                      help="comma-separated list (default: %(default)s)")
    chk = sub.add_parser("check", help="validate a session file and print the resolved values")
    chk.add_argument("session", help="session YAML")
    chk.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return parser


def _parse_controllers(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in kinds if k not in CONTROLLER_KINDS]
    if bad or not kinds:
        raise UsageError(f"--controllers: {bad[0] if bad else text!r} is not a controller; "
                         f"choose from {', '.join(CONTROLLER_KINDS)}")
    return kinds


def format_table(reports: list[dict]) -> str:
    head = (f"{'controller':<10} {'e_M um':>8} {'e_F um':>8} {'e_rms um':>9} {'u_rms N':>8} "
            f"{'c_u':>6}  parameter error % (final estimate)")
    lines = [head, "-" * len(head)]
    for r in reports:
        m = r["metrics"]
        row = (f"{r['controller']:<10} {m['e_max_m'] * 1e6:8.2f} {m['e_final_max_m'] * 1e6:8.2f} "
               f"{m['e_rms_m'] * 1e6:9.3f} {m['u_rms']:8.2f} {m['c_u']:6.3f}  ")
        p = r.get("parameters")
        if p:
            row += "  ".join(f"{n} {e:.2f} ({f:.4g})" for n, e, f in zip(p["names"], p["error_pct"], p["final"]))
        else:
            row += "-"
        lines.append(row)
    return "\n".join(lines)


def _loop_line(r: dict) -> str:
    lp = r["loop"]
    sim_rate = r["duration_s"] / r["wall_s"] if r["wall_s"] > 0 else float("inf")
    return (f"{r['controller']}: {lp['cycles']} cycles at {r['rate_hz']:g} Hz, control step "
            f"p50 {lp['compute_p50_us']:.1f} us / p99 {lp['compute_p99_us']:.1f} us, "
            f"{sim_rate:.1f} simulated s per wall s")


def _warn_about_gains(session) -> None:
    message = gain_warning(session)
    if message:
        print(f"motor-twin: {message}", file=sys.stderr)


def _write_report(path: str | None, payload: dict) -> None:
    if path:
        Path(path).write_text(json.dumps(payload, indent=2) + "\n")
        print(f"report written to {path}")


def cmd_run(args) -> int:
    overrides = list(args.overrides)
    if args.controller:
        overrides.append(f"controller.kind={args.controller}")
    session = load_session(args.session, overrides)
    _warn_about_gains(session)
    result = run_session(session)
    print(format_table([result.report]))
    print(_loop_line(result.report))
    _write_report(args.report, result.report)
    return 0


def cmd_compare(args) -> int:
    kinds = _parse_controllers(args.controllers)
    session = load_session(args.session, args.overrides)
    _warn_about_gains(session)
    reports = []
    for kind in kinds:
        reports.append(run_session(session, kind).report)
    print(format_table(reports))
    for r in reports:
        print(_loop_line(r))
    _write_report(args.report, {"runs": reports})
    return 0


def cmd_check(args) -> int:
    session = load_session(args.session, args.overrides)
    default_trajectory(session)          # a CSV trajectory is read and checked here too
    for key, value in describe(session):
        print(f"{key:<48} {value}")
    print(f"{args.session}: valid")
    return 0


COMMANDS = {"run": cmd_run, "compare": cmd_compare, "check": cmd_check}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except (ConfigError, TrajectoryError, UsageError) as exc:
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("motor-twin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
