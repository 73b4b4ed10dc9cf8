#!/usr/bin/env python3
"""Whole-process `motor-twin sweep` against a one-core C port of the DIARC loop, in one run.

    .venv/bin/python tools/bench_sweep.py [--c-reference PATH/diarc.c] [--sessions 1000]
                                          [--stiction-sessions 300] [--electrical-sessions 100]
                                          [--no-split] [--against-scalar] [--workers N]

Prints
  * the C port's simulated s per wall s on one core (built with its header's gcc line into a
    temporary directory and run here, before and after each sweep, so that a change of load
    shows); without ``--c-reference`` the ratios are skipped and one line says how to get them;
  * the wall time of the real command, from its start to its exit, of a sweep of N default
    sessions, of M sessions under stiction (``configs/stiction.yaml`` as base) and of K sessions
    of the electrical motor (``configs/electrical.yaml``: the derived design's loop), each swept
    over ``seed`` (which changes no row's values: the default session draws no random
    disturbance), as simulated s per wall s and as a ratio to the C port (mean of the two
    C runs beside it);
  * the split of each sweep's wall time, from a second run of the same command in a child
    process whose phases are timed: process start, imports, kernel compile or cache load (for
    the electrical motor: its design module's loop, batch/pack_derived.py),
    session building (config load and checks; packing into the kernel's arrays), kernel,
    rows (metrics, offline excitation, health records), table and Parquet, summary, exit;
    with worker processes, the parent's wait for them, and what the workers spend inside
    (each share timed in its worker: packing, kernel, rows, the hand-over, and the idle time
    at the end while the last share runs).
``--against-scalar`` adds the batch engine against the in-process scalar loop (the figures of
docs/campaigns.md). Targets: 1000 default sessions >= 1.6 x the C port (80 % of two cores),
300 stiction sessions >= 1.0 x.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD_LINE = ["gcc", "-O2", "-march=native", "-ffp-contract=off"]
C_REPS = 300         # about 3-8 s of C: a sustained figure, under the same load as a sweep


def sweep_file(directory: Path, name: str, base: Path, sessions: int) -> Path:
    path = directory / f"{name}.yaml"
    path.write_text(f"base: {json.dumps(str(base))}\nsamples: {sessions}\nseed: 1\n"
                    f"axes:\n  seed: {{randint: [1, 1000000000]}}\n", encoding="utf-8")
    return path


def command() -> list[str]:
    script = Path(sys.executable).with_name("motor-twin")
    return [str(script)] if script.exists() else [sys.executable, "-m", "motor_twin.cli"]


class CPort:
    """The C port, built once into ``directory``; ``rate()`` runs it and returns its
    simulated s per wall s on one core (median of its repetitions)."""

    def __init__(self, source: Path, directory: Path):
        self.exe = directory / "diarc"
        cmd = BUILD_LINE + ["-o", str(self.exe), str(source), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"bench_sweep: {' '.join(cmd)} failed: {done.stderr.strip()}")

    def rate(self) -> tuple[float, float, float]:
        """(sustained: all repetitions' simulated s over their wall s; the median repetition's,
        the figure the port prints; simulated s per CPU s of the whole process). On a shared
        machine the median of short runs picks the runs that had a core to themselves; the
        sustained figure shares the load as a sweep does, and is the one the ratios use."""
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run([str(self.exe), "--reps", str(C_REPS)], capture_output=True, text=True, check=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        res = json.loads(out.stdout)
        sim = res["sim_s"] * (len(res["runs_s"]) + 1)          # the timed runs and the untimed one
        return (res["sim_s"] * len(res["runs_s"]) / sum(res["runs_s"]), float(res["simsec_per_wallsec"]),
                sim / cpu)


def sweep_args(path, out, workers: int | None) -> list[str]:
    return ["sweep", str(path), "-o", str(out), "--no-progress"] + ([] if workers is None else
                                                                     ["--workers", str(workers)])


def whole_sweep(path: Path, out: Path, workers: int | None = None) -> tuple[float, float]:
    """(wall s of ``motor-twin sweep PATH`` from the process's start to its exit, the CPU s
    it used: their ratio is the cores it had)."""
    out.unlink(missing_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(command() + sweep_args(path, out, workers),
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"bench_sweep: motor-twin sweep {path} failed: {done.stderr.strip()}")
    return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def simulated_s(path: Path) -> float:
    """Simulated seconds of a sweep (each run's session length, as the kernel runs it)."""
    from motor_twin.control.trajectory import default_trajectory, session_cycles
    from motor_twin.sweep.spec import load_sweep

    sweep = load_sweep(path)
    total, seen = 0.0, {}
    for r in sweep.runs():
        s = sweep.session(r.values)
        key = (s.trajectory, s.duration_s, s.rate_hz)
        if key not in seen:
            seen[key] = session_cycles(s, default_trajectory(s)) / s.rate_hz
        total += seen[key]
    return total


def split(path: Path, out: Path, workers: int | None = None) -> tuple[dict, float]:
    """The phases of one run of the command, timed in a child process, and its whole wall s."""
    out.unlink(missing_ok=True)
    launch = time.time()
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, __file__, "--split-child", str(path), str(out), repr(launch),
                           "0" if workers is None else str(workers)],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    end = time.time()
    if done.returncode != 0:
        raise SystemExit(f"bench_sweep: the timed child failed: {done.stderr.strip()}")
    phases = json.loads(done.stdout.strip().splitlines()[-1])
    phases["exit"] = end - phases.pop("_end")
    return phases, wall


PHASES = (("start", "process start (interpreter)"), ("imports", "imports"),
          ("load", "kernel compile or cache load"), ("config", "session building: config load, checks"),
          ("pack", "session building: packing"), ("kernel", "kernel"),
          ("workers", "worker processes: the parent waits"),
          ("rows", "rows: metrics, Theorem 1, estimates"), ("excitation", "rows: offline excitation (47)"),
          ("health", "rows: health records"), ("table", "table and Parquet"),
          ("summary", "summary"), ("other", "other"), ("exit", "exit"))
# what the worker processes spend, each share timed inside its worker (summed over the workers)
WORKER_PHASES = (("pack", "packing"), ("load", "kernel cache load"), ("kernel", "kernel"),
                 ("rows", "rows: metrics, Theorem 1, estimates"), ("excitation", "rows: offline excitation (47)"),
                 ("health", "rows: health records"), ("other", "other (imports, run_many, scalar-loop runs)"),
                 ("transfer", "hand-over: fork, queue, rows back to the parent"),
                 ("idle", "idle at the end (waiting for the last share)"))


def print_split(phases: dict, wall: float) -> None:
    print(f"  split of a second run ({wall:.2f} s wall, phases timed):")
    for key, name in PHASES:
        v = phases.get(key, 0.0)
        if v or key not in ("rows", "excitation", "health", "pack", "kernel", "workers"):
            print(f"    {name:<40} {v:7.2f} s  {100.0 * v / wall:5.1f} %")
    inside = phases.get("in_workers")
    if inside:
        total = inside["span"]
        print(f"  inside the {inside['count']} worker processes ({total:.2f} s: each one's wall time from the "
              f"fork to the last share's rows, summed):")
        for key, name in WORKER_PHASES:
            v = inside.get(key, 0.0)
            print(f"    {name:<46} {v:7.2f} s  {100.0 * v / total:5.1f} %")


def split_child(path: str, out: str, launch: float, workers: int) -> int:
    """Run the sweep command as `motor-twin` does, with its phases timed (stdout: one JSON line).

    The timers below wrap the engine's functions before the workers are forked, so each worker
    times its own shares with them; a share's figures ride back on its first row (``_bench``)
    and are taken off before the table sees the rows."""
    t_start = time.time()
    import motor_twin.cli as cli
    from motor_twin.batch import engine, pack
    from motor_twin.sweep import local_pool, runner, spec, summary

    t_imported = time.time()
    spent = {k: 0.0 for k, _ in PHASES}
    spent["start"] = t_start - launch
    spent["imports"] = t_imported - t_start
    parent = os.getpid()
    inside = {k: 0.0 for k, _ in WORKER_PHASES}
    shares: list = []                        # (pid, start, end) of every share a worker ran
    pool = {}

    def timed(owner, name, phase):
        inner = getattr(owner, name)

        def wrapper(*a, **kw):
            t = time.perf_counter()
            try:
                return inner(*a, **kw)
            finally:
                spent[phase] += time.perf_counter() - t
        setattr(owner, name, wrapper)

    def timed_less(owner, name, phase, nested):
        """``timed``, less the time of the phases ``nested`` timed inside it."""
        inner = getattr(owner, name)

        def wrapper(*a, **kw):
            before = sum(spent[k] for k in nested)
            t = time.perf_counter()
            try:
                return inner(*a, **kw)
            finally:
                spent[phase] += time.perf_counter() - t - (sum(spent[k] for k in nested) - before)
        setattr(owner, name, wrapper)

    loaded = []

    def run_kernel(self, serial=False):
        if not loaded:                      # the dispatcher's cache lookup (or compile) alone
            import numba

            t = time.perf_counter()
            self.kernel(serial).compile(tuple(numba.typeof(a) for a in self.arguments()))
            spent["load"] += time.perf_counter() - t
            loaded.append(True)
        t = time.perf_counter()
        try:
            return kernel_run(self, serial)
        finally:
            spent["kernel"] += time.perf_counter() - t

    kernel_run = pack.Packed.run
    pack.Packed.run = run_kernel
    # the derived design's loop (the electrical motor): its first call per design module is
    # the compile or cache load, every call's run is the kernel's time
    from motor_twin.batch import pack_derived

    new_loop = pack_derived._new_loop

    def derived_loop(*a, **kw):
        loop = new_loop(*a, **kw)
        first = []

        def run(*args):
            if not first:
                import numba

                t = time.perf_counter()
                loop.compile(tuple(numba.typeof(x) for x in args))
                spent["load"] += time.perf_counter() - t
                first.append(True)
            t = time.perf_counter()
            try:
                return loop(*args)
            finally:
                spent["kernel"] += time.perf_counter() - t
        return run
    pack_derived._new_loop = derived_loop
    timed(spec.Sweep, "session", "config")
    timed(pack.Packed, "__init__", "pack")
    timed(engine, "_excitation_cells", "excitation")
    timed_less(engine, "_batch_rows", "rows", ("pack", "kernel", "load", "excitation"))
    timed_less(engine, "_derived_rows", "rows", ("kernel", "load"))
    task = runner.run_batch_task
    measured = ("pack", "load", "kernel", "rows", "excitation", "health")

    def share_task(items, threads=None, record=None):
        before = {k: spent[k] for k in measured}
        t0, t = time.time(), time.perf_counter()
        if record is not None:
            inner_record = record

            def record(*a, **kw):
                tr = time.perf_counter()
                try:
                    return inner_record(*a, **kw)
                finally:
                    spent["health"] += time.perf_counter() - tr
        rows = task(items, threads) if record is None else task(items, threads, record)
        if os.getpid() != parent and rows:
            took = time.perf_counter() - t
            d = {k: spent[k] - before[k] for k in measured}
            d["other"] = took - sum(d.values())
            rows[0]["_bench"] = {"phases": d, "pid": os.getpid(), "start": t0, "end": time.time()}
        return rows
    runner.run_batch_task = share_task
    # the parent sees the wall time it waits for the workers' rows
    pooled = runner.run_batches
    inner_load = local_pool._load_kernel

    def load_kernel(*a, **kw):
        # the one session it packs to type the kernel's arguments counts as packing
        t, packing = time.perf_counter(), spent["pack"]
        try:
            return inner_load(*a, **kw)
        finally:
            spent["load"] += time.perf_counter() - t - (spent["pack"] - packing)
            pool["start"] = time.time()
    local_pool._load_kernel = load_kernel

    def workers_wait(*a, **kw):
        it = pooled(*a, **kw)
        while True:
            t, before = time.perf_counter(), spent["load"] + spent["pack"]
            try:
                rows = next(it)
            except StopIteration:
                pool["end"] = time.time()
                return
            finally:
                spent["workers"] += time.perf_counter() - t - (spent["load"] + spent["pack"] - before)
            for row in rows:
                b = row.pop("_bench", None)
                if b:
                    shares.append((b["pid"], b["start"], b["end"]))
                    for k, v in b["phases"].items():
                        inside[k] += v
            yield rows
    runner.run_batches = workers_wait
    timed(runner, "_to_table", "table")
    timed(runner.pq.ParquetWriter, "write_table", "table")
    timed(runner.pq.ParquetWriter, "close", "table")
    timed(runner, "_read", "table")
    timed(summary, "summarize", "summary")
    timed(summary, "format_summary", "summary")
    t = time.perf_counter()
    args = ["sweep", path, "-o", out, "--no-progress"] + (["--workers", str(workers)] if workers else [])
    with open(os.devnull, "w") as sink:
        stdout, sys.stdout = sys.stdout, sink
        try:
            rc = cli.main(args)
        finally:
            sys.stdout = stdout
    total = time.perf_counter() - t
    spent["other"] = total - sum(spent[k] for k in ("load", "config", "pack", "kernel", "workers", "rows",
                                                     "excitation", "health", "table", "summary"))
    if shares and "end" in pool:
        pids = sorted({pid for pid, _, _ in shares})
        last = {pid: max(e for p, _, e in shares if p == pid) for pid in pids}
        busy = {pid: sum(e - b for p, b, e in shares if p == pid) for pid in pids}
        inside["transfer"] = sum(last[pid] - pool["start"] - busy[pid] for pid in pids)
        inside["idle"] = sum(pool["end"] - last[pid] for pid in pids)
        inside["span"] = len(pids) * (pool["end"] - pool["start"])
        inside["count"] = len(pids)
        spent["in_workers"] = inside
    spent["_end"] = time.time()
    print(json.dumps(spent))
    if rc == 0 and "sweep" in cli.exit_codes.ENDS_WITHOUT_TEARDOWN:
        # the command, as its process's own, ends here without the interpreter's teardown
        sys.stdout.flush()
        os._exit(rc)
    return rc


def numpy_plant_rate(session, sessions: int, cycles: int) -> float:
    """Simulated s per wall s of the smooth plant's RK4 alone, numpy across the batch: what
    numpy over sessions would reach before any controller (the case against numba)."""
    import numpy as np

    m = session.motor
    h = session.period_s / m.substeps
    x, v = np.zeros(sessions), np.zeros(sessions)
    minv, b = np.full(sessions, 1.0 / m.mass), np.full(sessions, m.viscous)
    af, c = np.full(sessions, m.coulomb), np.full(sessions, 10.0 + m.offset)
    inv = 1.0 / m.friction_velocity
    t0 = time.perf_counter()
    for _ in range(cycles):
        for _ in range(m.substeps):
            a1 = (c - b * v - af * np.tanh(v * inv)) * minv
            v2 = v + 0.5 * h * a1
            a2 = (c - b * v2 - af * np.tanh(v2 * inv)) * minv
            v3 = v + 0.5 * h * a2
            a3 = (c - b * v3 - af * np.tanh(v3 * inv)) * minv
            v4 = v + h * a3
            a4 = (c - b * v4 - af * np.tanh(v4 * inv)) * minv
            x = x + h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
            v = v + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
    return sessions * cycles * session.period_s / (time.perf_counter() - t0)


def against_scalar(sessions: int, runs: int = 3) -> None:
    """The batch engine against the in-process scalar loop (loop before and after the batch)."""
    from motor_twin.batch.engine import run_many
    from motor_twin.config import load_session
    from motor_twin.control.trajectory import default_trajectory, session_cycles
    from motor_twin.runtime.session import run_session

    session = load_session()
    run_many([(session, "diarc")] * 2)                       # compile or load the cached kernel

    def scalar() -> float:
        sim = loop = 0.0
        for _ in range(runs):
            r = run_session(session, "diarc")
            loop += r.report["wall_s"]
            sim += r.report["duration_s"]
        return sim / loop

    before = scalar()
    t0 = time.perf_counter()
    run_many([(session, "diarc")] * sessions)
    wall = time.perf_counter() - t0
    after = scalar()
    batch = sessions * session_cycles(session, default_trajectory(session)) / session.rate_hz / wall
    print(f"batch engine in process: {batch:8.1f} simulated s per wall s ({sessions} sessions); scalar loop "
          f"{before:.1f} before, {after:.1f} after; ratio {batch / (0.5 * (before + after)):.1f} x (target >= 20 x)")
    print(f"numpy across {sessions} sessions, plant RK4 alone: {numpy_plant_rate(session, sessions, 2000):.1f} "
          f"simulated s per wall s (2000 cycles; the kernel runs plant + controller + estimator)")


def main() -> int:
    if len(sys.argv) == 6 and sys.argv[1] == "--split-child":
        sys.path.insert(0, str(ROOT))
        return split_child(sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--c-reference", metavar="PATH", type=Path,
                    help="the C port of the DIARC loop (diarc.c); built with gcc and timed here")
    ap.add_argument("--sessions", type=int, default=1000, help="default sessions (default %(default)s)")
    ap.add_argument("--stiction-sessions", type=int, default=300, help="stiction sessions (default %(default)s)")
    ap.add_argument("--electrical-sessions", type=int, default=100,
                    help="electrical motor sessions (default %(default)s; 0: none)")
    ap.add_argument("--no-split", action="store_true", help="only the whole-process timings")
    ap.add_argument("--workers", type=int, metavar="N",
                    help="passed to motor-twin sweep (default: its own, one process per core); --workers 1 "
                         "gives the per-CPU figure without the other core's share of the machine")
    ap.add_argument("--against-scalar", action="store_true", help="also the batch engine against the scalar loop")
    args = ap.parse_args()
    if args.c_reference is not None and not args.c_reference.is_file():
        ap.error(f"--c-reference {args.c_reference}: no such file")
    if args.c_reference is not None and shutil.which("gcc") is None:
        ap.error("--c-reference: gcc is not on PATH")
    sys.path.insert(0, str(ROOT))
    print(f"machine: {os.cpu_count()} cores, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        tmp = Path(tmp)
        c = CPort(args.c_reference, tmp) if args.c_reference else None
        cases = [("default", ROOT / "configs" / "default.yaml", args.sessions),
                 ("stiction", ROOT / "configs" / "stiction.yaml", args.stiction_sessions),
                 ("electrical", ROOT / "configs" / "electrical.yaml", args.electrical_sessions)]
        cases = [case for case in cases if case[2] > 0]
        files = [(name, sweep_file(tmp, name, base, n), n) for name, base, n in cases]
        whole_sweep(sweep_file(tmp, "warm", ROOT / "configs" / "default.yaml", 2), tmp / "warm.parquet")
        if c is None:
            print("C port: skipped (no ratios); to get them: --c-reference PATH/diarc.c "
                  "(the C port of the DIARC loop, built here with gcc)")
        rate_c = None
        if c:
            rate_c, median, cpu_c = c.rate()
            print(f"C port, one core:        {rate_c:8.1f} simulated s per wall s over {C_REPS} runs "
                  f"(median run {median:.1f}; {cpu_c:.1f} per CPU s)")
        for name, path, n in files:
            sim = simulated_s(path)
            wall, cpu = whole_sweep(path, tmp / f"{name}.parquet", args.workers)
            rate = sim / wall
            line = (f"motor-twin sweep, {n:5d} {name + ' sessions:':<18} {wall:6.2f} s wall ({cpu / wall:.2f} cores), "
                    f"{rate:7.1f} simulated s per wall s")
            if c:
                rate_after, _, cpu_after = c.rate()
                ref = 0.5 * (rate_c + rate_after)
                target = {"default": " (target >= 1.6 x;", "stiction": " (target >= 1.0 x;"}.get(name, " (")
                line += (f", {rate / ref:5.2f} x the C port{target} "
                         f"C {rate_c:.0f} before, {rate_after:.0f} after)")
                per_cpu = (sim / cpu) / (0.5 * (cpu_c + cpu_after))
                line += (f"\n  per CPU s: {sim / cpu:.1f} simulated s, {per_cpu:.2f} x the C port's; "
                         f"on two cores of its own at that rate: {2 * per_cpu:.2f} x, less its one-core phases")
                rate_c, cpu_c = rate_after, cpu_after
            print(line)
            if not args.no_split:
                phases, split_wall = split(path, tmp / f"{name}-split.parquet", args.workers)
                print_split(phases, split_wall)
        print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.against_scalar:
        against_scalar(args.sessions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
