"""``build_parser``: the arguments of every subcommand (sweep's are cmd_sweep.py's, beside its command).
A bad argument is a UsageError, like every other bad input."""

from __future__ import annotations

import argparse

from motor_twin.cli.errors import UsageError
from motor_twin.config import CONTROLLER_KINDS, describe, load_session
from motor_twin.cli.cmd_sweep import add_sweep_parser


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, like every other bad input
        if "unrecognized arguments: --" in message:      # a config key given as a flag?
            flag = message.split("unrecognized arguments: --", 1)[1].split()[0].split("=")[0]
            key = _config_key_like(flag.replace("-", "_"))
            if key:
                message += f" (a config key? use --set {key}=...)"
        raise UsageError(message)


def _config_key_like(name: str) -> str | None:
    """The dotted config key whose last part starts with ``name`` (duration -> duration_s)."""
    keys = [k.split()[0] for k, _ in describe(load_session())]
    hits = [k for k in keys if k.split(".")[-1].startswith(name)]
    return hits[0] if len(hits) == 1 else None


def _session_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", nargs="?", help="session YAML (default: the built-in default session)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key by its dotted name, value read as YAML "
                        "(e.g. --set motor.mass=3.0); repeatable")
    p.add_argument("--report", metavar="OUT.json", help="write the report as JSON")


def add_rerun_option(p: argparse.ArgumentParser) -> None:
    """``--rerun MODE`` (repeatable) for any command that runs a session (run, compare, drive)."""
    p.add_argument("--rerun", dest="rerun", action="append", metavar="MODE",
                   help="Rerun telemetry: off | spawn | connect[=URL] | save=PATH.rrd | live-rate=HZ (samples per "
                        "session second to a live viewer, default 200; files get every cycle); repeatable "
                        "(viewer and file at once); default: telemetry.rerun of the session")


def _health_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--health", metavar="STORE",
                   help="append the session's health record (estimates, confidence, conditions) to this "
                        "store, an SQLite file or a postgresql:// URL (shorthand for --set health.store=...; "
                        "motor-twin health STORE reads it)")


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drive", choices=("twin", "cia402"),
                   help="shorthand for --set drive.kind=...: the twin on the bus, or any CiA 402 drive")
    p.add_argument("--clock", choices=("lockstep", "realtime"), help="shorthand for --set clock=...")
    p.add_argument("--in-process", action="store_true",
                   help="no bus: drive the plant directly (same timing; for comparisons and benchmarks)")
    p.add_argument("--reset-fault", action="store_true",
                   help="reset a latched drive fault before enabling (shorthand for --set drive.reset_fault=true); "
                        "without it a drive in fault is refused with its error code")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("motor-twin")
    except PackageNotFoundError:
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="motor-twin", description="motor-twin: a linear-motor drive "
                     "twin with Yao's DIARC controller.")
    parser.add_argument("--version", action="version", version=f"motor-twin {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run one drive session")
    _session_args(run)
    run.add_argument("--controller", choices=CONTROLLER_KINDS, help="shorthand for --set controller.kind=...")
    add_rerun_option(run)
    _health_arg(run)
    _bus_args(run)
    run.add_argument("--frames", metavar="OUT.log",
                     help="log every bus frame (.log candump, .asc, .blf, ... by suffix)")
    run.add_argument("--frames-time", choices=("virtual", "epoch"), default="virtual",
                     help="timestamps of a lockstep frame log: virtual (from 0, the default) or epoch (the wall "
                          "clock at the start added, for can-utils' log2asc)")
    cmp_ = sub.add_parser("compare", help="run the same scenario under several controllers")
    _session_args(cmp_)
    cmp_.add_argument("--controllers", default=None,
                      help=f"comma-separated list (default: {','.join(CONTROLLER_KINDS)}; "
                           f"without pid for motor.model electrical)")
    add_rerun_option(cmp_)
    _health_arg(cmp_)
    _bus_args(cmp_)
    drv = sub.add_parser("drive", help="run the twin drive node alone on the configured bus "
                         "(for a controller in another process or a third-party CANopen master)")
    _session_args(drv)
    drv.add_argument("--frames", metavar="OUT.log", help="log every bus frame")
    drv.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    drv.add_argument("--nodes", metavar="ID,ID,...",
                     help="serve one twin node per id, each a copy of the session's drive, in this one "
                          "process (default: drive.node_id alone)")
    drv.add_argument("--clock", choices=("lockstep", "realtime"), default="realtime",
                     help="realtime (default): the motor moves with the wall clock; lockstep: exactly one "
                          "cycle period per SYNC, for a master that runs --clock lockstep in another process")
    add_rerun_option(drv)
    chk = sub.add_parser("check", help="validate a session file and print the resolved values")
    chk.add_argument("session", help="session YAML")
    chk.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config key by its dotted name (as for run); repeatable")
    chk.add_argument("--drive", action="store_true",
                     help="also check the session against the live drive on the bus (identity, modes, "
                          "scaling, PDO mapping), reading only: nothing is written, nothing enabled")
    twc = sub.add_parser("twin-config", help="a session file whose twin matches the axis a recording came from")
    twc.add_argument("recording", metavar="RUN.rrd", help="a recording of run/compare against the axis")
    twc.add_argument("-o", "--output", required=True, metavar="AXIS.yaml", help="the session file to write")
    twc.add_argument("--run", metavar="LABEL", help="which run of the recording (default: its first diarc or iarc run)")
    scn = sub.add_parser("scan", help="list the nodes answering on the configured bus (reads only)")
    scn.add_argument("session", nargs="?", default=None, help="session YAML (default: the built-in defaults)")
    scn.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config key by its dotted name; repeatable")
    ins = sub.add_parser("inspect", help="read Rerun recordings back: metadata, metrics, export")
    ins.add_argument("recordings", nargs="+", metavar="RUN.rrd", help="recordings of run/compare")
    ins.add_argument("--report", metavar="OUT.json", help="write the recomputed report as JSON")
    ins.add_argument("--csv", metavar="OUT.csv", help="export every per-cycle signal as CSV")
    ins.add_argument("--parquet", metavar="OUT.parquet", help="export every per-cycle signal as Parquet")
    add_sweep_parser(sub)
    _report_parser(sub)
    hl = sub.add_parser("health", help="health of each axis from its sessions' estimates: drift, steps, "
                        "baseline, simulated life, export (motor-twin health STORE; health baseline|simulate|export)",
                        add_help=False)
    hl.add_argument("health_args", nargs=argparse.REMAINDER)
    return parser


def health_subparser(form: str) -> argparse.ArgumentParser:
    """The arguments of one form of ``motor-twin health`` (status, baseline, simulate, export)."""
    if form == "status":
        p = _Parser(prog="motor-twin health", description="per axis and parameter: baseline, latest value, "
                    "change, state (ok / drift / step / not identified); exit 3 when an alarm stands. Other forms: "
                    "motor-twin health baseline|simulate|export ... --help")
        p.add_argument("store", metavar="STORE", help="the SQLite health store run/compare --health wrote")
        p.add_argument("--axis", metavar="ID", help="only this axis")
        p.add_argument("--json", metavar="OUT.json", help="write the same for scripts")
        p.add_argument("--report", metavar="HEALTH.html", help="a page per store: each parameter's trend with its "
                       "baseline band, confidence bars, not-identified sessions greyed, changes and alarms marked")
        p.add_argument("--png", metavar="DIR", help="also write each plot of --report as a PNG into DIR")
        p.add_argument("--baseline-sessions", type=int, default=20, metavar="N",
                       help="identified sessions the baseline is fitted on (default 20) unless marked")
        p.add_argument("--without-conditions", action="store_true",
                       help="ignore the recorded conditions (temperature, speed): a plain mean baseline")
        p.add_argument("--temperature-coefficient", action="append", metavar="PARAMETER=PER_K",
                       help="a known relative temperature coefficient (e.g. viscous=-0.005): that parameter is compared "
                            "at 20 C instead of fitting a slope on its baseline; repeatable")
    elif form == "baseline":
        p = _Parser(prog="motor-twin health baseline", description="mark the sessions an axis's baseline is fitted on")
        p.add_argument("store", metavar="STORE")
        p.add_argument("--axis", required=True, metavar="ID")
        p.add_argument("--sessions", required=True, metavar="FIRST..LAST")
        p.add_argument("--controller", choices=CONTROLLER_KINDS, help="only this controller's history")
    elif form == "simulate":
        p = _Parser(prog="motor-twin health simulate", description="simulate an axis's life (configs/life/*.yaml) "
                    "into a health store")
        p.add_argument("life", metavar="LIFE.yaml")
        p.add_argument("-o", "--output", required=True, metavar="STORE", help="the store to write (must not exist)")
        p.add_argument("--sessions", type=int, help="override the life's number of sessions")
        p.add_argument("--seed", type=int, help="override the life's seed")
    else:
        p = _Parser(prog="motor-twin health export", description="one Parquet row per record")
        p.add_argument("store", metavar="STORE")
        p.add_argument("-o", "--output", required=True, metavar="OUT.parquet")
    return p


def _report_parser(sub) -> None:
    rep = sub.add_parser("report", help="one self-contained HTML page (plots inline) from recordings, to share")
    rep.add_argument("recordings", nargs="+", metavar="RUN.rrd", help="recordings of run/compare, side by side")
    rep.add_argument("-o", "--output", required=True, metavar="REPORT.html", help="the page to write")
    rep.add_argument("--png", metavar="DIR", help="also write each plot as a PNG into DIR")
