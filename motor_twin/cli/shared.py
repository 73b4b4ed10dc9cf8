"""What several commands use: the session from the arguments, Rerun telemetry opened and
closed, the results table and the report's lines, and writing an output file (a failed
write is an OutputError: exit 1)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from pathlib import Path

from motor_twin.cli.errors import OutputError
from motor_twin.config import PARAMETER_NAMES, load_session, parse_rerun_modes
from motor_twin.telemetry.incomplete import IncompleteOutputs
from motor_twin.telemetry.output_paths import disk_reason, rrd_complete


def _session_from(args, extra=()) -> object:
    overrides = list(args.overrides) + list(extra)
    if getattr(args, "drive", None):
        overrides.append(f"drive.kind={args.drive}")
    if getattr(args, "clock", None):
        overrides.append(f"clock={args.clock}")
    if getattr(args, "reset_fault", False):
        overrides.append("drive.reset_fault=true")
    session = load_session(args.session, overrides)
    if getattr(args, "health", None):
        # into the session itself, so its recording names the store (motor-twin report reads it);
        # set after loading: a path is not a YAML value to parse
        session = dataclasses.replace(session, health=dataclasses.replace(session.health, store=args.health))
    return session


def open_rerun(args, session, labels, process: bool = False):
    """The command's Rerun telemetry (None when off): ``--rerun`` replaces telemetry.rerun.
    ``process``: a child process owns the Rerun stream (the loop only fills shared memory).

    Imports Rerun only when it is used: the SDK is large and ``off`` must cost nothing."""
    if args.rerun:
        modes = parse_rerun_modes(args.rerun, "--rerun")
    else:
        modes = parse_rerun_modes(session.telemetry.rerun, "telemetry.rerun")
    if not modes:
        return None
    params = PARAMETER_NAMES if any(k != "pid" for k in labels) else ()
    if process:
        from motor_twin.telemetry.child import TelemetryProcess

        return TelemetryProcess(modes, labels, params)
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    return RerunTelemetry(modes, labels, params)


def close_rerun(telemetry, incomplete: IncompleteOutputs) -> None:
    """Close the command's Rerun telemetry; a recording cut short is noted in ``incomplete``."""
    if telemetry is None:
        return
    telemetry.close()
    for path in telemetry.files:
        if not rrd_complete(path):        # cut short (a full disk): never announced as written
            incomplete.note(path, disk_reason(path) or "the recording has no footer: cut short")
            continue
        bin_dir = Path(os.path.relpath(Path(sys.executable).parent))
        print(f"recording written to {path}\n  inspect: {bin_dir / 'motor-twin'} inspect {path}\n"
              f"  view:    {bin_dir / 'rerun'} {path}")


def format_table(reports: list[dict], labels: list[str] | None = None) -> str:
    """The results table, within 100 columns (the final estimates: estimates_lines)."""
    from motor_twin.telemetry.tables import fixed_width, metric_table

    header, rows = metric_table(reports, labels)
    header = [h.replace(" err %", " %") for h in header]
    table = fixed_width(header, rows)
    if max(len(line) for line in table.splitlines()) > 100:
        # many parameters (the electrical motor's seven): the errors get a table of their own
        table = (fixed_width(header[:6], [r[:6] for r in rows]) + "\n\n"
                 + fixed_width(header[:1] + header[6:], [r[:1] + r[6:] for r in rows]))
    if len(header) > 6:
        table += "\n(parameter columns: the final estimate's error in % of the truth)"
    return table


def estimates_lines(reports: list[dict], labels: list[str] | None = None) -> list[str]:
    """One line per run with parameters: its final estimates (the table has their errors)."""
    from motor_twin.telemetry.schema import parameter_unit

    labels = labels or [r["controller"] for r in reports]
    out = []
    for r, label in zip(reports, labels):
        p = r.get("parameters")
        if p:
            out.append(f"{label} final estimates: " + ", ".join(
                f"{n} {f:.4g}{' ' + parameter_unit(n) if parameter_unit(n) else ''}"
                for n, f in zip(p["names"], p["final"])))
    return out


def _loop_line(r: dict, label: str | None = None) -> str:
    lp = r["loop"]
    sim_rate = r["duration_s"] / r["wall_s"] if r["wall_s"] > 0 else float("inf")
    return (f"{label or r['controller']}: {lp['cycles']} cycles at {r['rate_hz']:g} Hz, control step "
            f"p50 {lp['compute_p50_us']:.1f} us / p99 {lp['compute_p99_us']:.1f} us, "
            f"{sim_rate:.1f} simulated s per wall s")


def bus_rates_text(d: dict) -> str:
    """A drive report's bus speed: classical, or CAN FD's arbitration / data rates."""
    return (f"CAN FD {d['bitrate'] / 1e6:g} / {d['data_bitrate'] / 1e6:g} Mbit/s (PDOs in FD frames)"
            if d.get("fd") else f"{d['bitrate'] / 1e6:g} Mbit/s")


def _bus_line(r: dict) -> str | None:
    d = r.get("drive")
    if not d:
        return None
    f = d["frames"]
    # two lines: a run's figures stay within 100 columns
    rates = bus_rates_text(d)
    line = (f"bus {d['bus']} at {rates}: load {d['bus_load_pct']:.1f} %, "
            f"{d['cycle_bus_time_us']:.0f} us of frames per cycle\n"
            f"  frames: {f['sync']} SYNC / {f['tpdo']} TPDO / {f['rpdo']} RPDO, {f['emcy']} EMCY, "
            f"{f['unknown']} unknown")
    retries = (d.get("sdo") or {}).get("retries")
    if retries:                # the set-up survived lost answers: worth seeing on a slow bus
        line += (f"\n  {retries} SDO request{'s' if retries != 1 else ''} sent again (no answer within "
                 f"drive.sdo_timeout_s {d['sdo']['timeout_s']:g} s)")
    return line


def _clock_line(r: dict) -> str | None:
    c = r.get("clock")
    if not (c and c.get("cycles")):
        return None
    return (f"clock realtime ({c['method']}): lateness p50 {c['late_p50_us']:.1f} us, p99 "
            f"{c['late_p99_us']:.1f} us, max {c['late_max_us']:.0f} us\n"
            f"  {c['late_over_100us']} cycles > 100 us late, {c['missed']} missed"
            + (f"; spin margin {c['spin_us']:.0f} us" if c.get("spin_us") else ""))


def _hex(value) -> str:
    return "-" if value is None else f"0x{value:08X}"


def _json_safe(value):
    """NaN (a truth the run cannot know: a real drive) as null, so the file is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _writing(flag: str, path: str, write, incomplete: IncompleteOutputs) -> None:
    """Write an output file; a failure is noted in ``incomplete`` and raised as one line
    naming the flag and every file left incomplete so far (the results are printed). The
    path was checked before the run, so this is a failed write (a full disk), not bad
    input: exit 1."""
    try:
        write()
    except OSError as exc:
        incomplete.note(path, exc.strerror or str(exc))
        raise OutputError(f"--{flag} {path}: cannot write: " + incomplete.line()) from None


def _write_report(path: str | None, payload: dict, incomplete: IncompleteOutputs) -> None:
    if path:
        text = json.dumps(_json_safe(payload), indent=2, allow_nan=False) + "\n"
        _writing("report", path, lambda: Path(path).write_text(text), incomplete)
        print(f"report written to {path}")


def _end_outputs(path: str | None, payload: dict | None, incomplete: IncompleteOutputs,
                 health_error: str | None) -> None:
    """Write the report (``payload`` None: no run to report), then end the command with what
    went wrong: the files left incomplete in one line, a health store's failure printed
    before it; else the health store's failure alone. The runs' own lines are printed by
    then, so a failed output never hides them."""
    if payload is not None:
        try:
            _write_report(path, payload, incomplete)
        except OutputError:
            pass                             # noted: named below with the others
    if incomplete:
        if health_error:
            print(f"motor-twin: error: {health_error}", file=sys.stderr)
        raise OutputError(incomplete.line())
    if health_error:
        raise OutputError(health_error)
