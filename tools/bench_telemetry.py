#!/usr/bin/env python3
"""Benchmark: control-step compute p99 with Rerun telemetry on vs off, and recording size.

Same command, same process, same session: runs alternate off / on (save to a temporary
.rrd, the background streamer active) ``--repeats`` times, and the p99 of the control
step over all cycles of each mode is compared as a ratio (target <= 1.10). These VMs
freeze their vCPU now and then, so alternating runs and
pooling them is what makes the two figures comparable. The size is that of the last
recording written, for ``--duration`` seconds at the session rate (default 60 s, 2 kHz).

    .venv/bin/python tools/bench_telemetry.py                 # 60 s at 2 kHz, 3 repeats
    .venv/bin/python tools/bench_telemetry.py --duration 10   # shorter

``--realtime``: the same session against the wall clock (in-process plant, hybrid clock),
telemetry off, streamed by a child process (what realtime runs use), and streamed by a
thread in the loop's process (the old way), in this command: ``--duration`` seconds per
mode, as ``--chunks`` runs alternating between the modes; prints the cycles more than
100 us late and the missed cycles of each (targets: child = off on missed, late within
1.2x of off).

    .venv/bin/python tools/bench_telemetry.py --realtime      # 60 s per mode: 6 x 10 s, alternating
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from motor_twin.config import load_session, parse_rerun_modes  # noqa: E402
from motor_twin.runtime.session import run_session  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="session length in s (default 60)")
    ap.add_argument("--rate", type=float, default=2000.0, help="control rate in Hz (default 2000)")
    ap.add_argument("--repeats", type=int, default=3, help="off/on pairs (default 3)")
    ap.add_argument("--controller", default="diarc")
    ap.add_argument("--realtime", action="store_true", help="against the wall clock: lateness and missed cycles")
    ap.add_argument("--chunks", type=int, default=6, help="--realtime: runs per mode, alternating (default 6)")
    args = ap.parse_args(argv)
    if args.realtime:
        return realtime(args)
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    session = load_session(None, [f"duration_s={args.duration}", f"rate_hz={args.rate}",
                                  f"controller.kind={args.controller}"])
    compute = {"off": [], "on": []}
    wall = {"off": [], "on": []}
    size_mb = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        for i in range(args.repeats):
            for mode in ("off", "on"):
                t0 = time.perf_counter()
                if mode == "off":
                    result = run_session(session)
                else:
                    tel = RerunTelemetry(parse_rerun_modes([f"save={path}"]), [args.controller])
                    streamer = tel.streamer()
                    try:
                        result = run_session(session, observers=[streamer])
                    finally:
                        tel.close()
                    size_mb = path.stat().st_size / 1e6
                wall[mode].append(time.perf_counter() - t0)
                compute[mode].append(result.recorder.view("compute_us").copy())
                print(f"run {i + 1}/{args.repeats} telemetry {mode:>3}: p99 "
                      f"{np.percentile(compute[mode][-1], 99):6.2f} us, wall {wall[mode][-1]:.2f} s"
                      + (f", {streamer.batches} batches, longest send {streamer.send_s_max * 1e3:.1f} ms"
                         if mode == "on" else ""), flush=True)
    p99 = {m: float(np.percentile(np.concatenate(v), 99)) for m, v in compute.items()}
    p50 = {m: float(np.percentile(np.concatenate(v), 50)) for m, v in compute.items()}
    ratio = p99["on"] / p99["off"]
    cycles = int(round(args.duration * args.rate))
    print(f"control step p50: off {p50['off']:.2f} us, on {p50['on']:.2f} us")
    print(f"control step p99: off {p99['off']:.2f} us, on {p99['on']:.2f} us, ratio on/off {ratio:.3f} "
          f"({'within' if ratio <= 1.10 else 'OUTSIDE'} the 10 % target)")
    print(f"recording of {args.duration:g} s at {args.rate:g} Hz ({cycles} cycles): {size_mb:.1f} MB "
          f"({size_mb * 1e6 / cycles:.0f} bytes per cycle)")
    return 0 if ratio <= 1.10 else 1


def realtime(args) -> int:
    from motor_twin.runtime.clock import make_clock
    from motor_twin.telemetry.child import TelemetryProcess
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    # watchdog_cycles: a VM stall must not fault the in-process drive mid-run (as bench_bus)
    # --duration s per mode in all, as --chunks runs that alternate off / child / thread: this
    # VM's stalls (and other work on the host) then fall on the three modes alike
    chunk_s = args.duration / args.chunks
    session = load_session(None, [f"duration_s={chunk_s}", f"rate_hz={args.rate}", "clock=realtime",
                                  f"controller.kind={args.controller}", "drive.watchdog_cycles=1000"])
    totals = {m: {"late": 0, "missed": 0, "cycles": 0} for m in ("off", "child", "thread")}
    repeats = args.chunks
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        for i in range(repeats):
            for mode in ("off", "child", "thread"):
                kind = {"child": TelemetryProcess, "thread": RerunTelemetry}.get(mode)
                tel = kind(parse_rerun_modes([f"save={path}"]), [args.controller]) if kind else None
                try:
                    result = run_session(session, observers=[tel.streamer()] if tel else (),
                                         clock=make_clock("realtime"))
                finally:
                    if tel:
                        tel.close()
                c = result.report["clock"]
                for key, value in (("late", c["late_over_100us"]), ("missed", c["missed"]), ("cycles", c["cycles"])):
                    totals[mode][key] += value
                print(f"run {i + 1}/{repeats} ({chunk_s:g} s) telemetry {mode:>6}: {c['late_over_100us']:5d} cycles > 100 us late, "
                      f"{c['missed']:3d} missed, lateness p99 {c['late_p99_us']:6.1f} us, max {c['late_max_us']:6.0f} us",
                      flush=True)
    off, child = totals["off"], totals["child"]
    ratio = child["late"] / off["late"] if off["late"] else (1.0 if not child["late"] else float("inf"))
    ok = child["missed"] <= off["missed"] and ratio <= 1.2
    print(f"cycles > 100 us late: off {off['late']}, child process {child['late']} ({ratio:.2f}x off; target "
          f"<= 1.2x), thread in the loop's process {totals['thread']['late']}")
    print(f"missed cycles: off {off['missed']}, child process {child['missed']} (target: equal), thread "
          f"{totals['thread']['missed']}  -> {'within' if ok else 'OUTSIDE'} the targets")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
