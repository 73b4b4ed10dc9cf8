#!/usr/bin/env python3
"""Batch engine against the scalar reference loop, side by side in one run.

    .venv/bin/python tools/bench_sweep.py [--sessions 1000] [--scalar-runs 3] [--threads N]

Prints simulated seconds per wall second of
  * the scalar loop (``run_session`` in-process; the loop's own wall time, and the whole
    call with its report), run before and after the batch so that a change of load on the
    machine shows; the ratio uses the loop alone (the scalar side's best figure);
  * the batch engine (``motor_twin.batch.engine.run_many``) over N default 9 s DIARC
    sessions: packing, the compiled kernel on all cores numba may use, and the rows;
  * for the choice of engine: the plant alone (the RK4 of plant/motor.py) vectorized with
    numpy across the same N sessions, against the whole compiled loop.
Targets: batch >= 20 x the scalar loop, >= 1000 simulated s per wall s aggregate.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from motor_twin.config import load_session  # noqa: E402
from motor_twin.runtime.session import run_session  # noqa: E402


def scalar_rate(session, runs: int) -> tuple[float, float]:
    """(loop only, whole run_session call) simulated s per wall s."""
    sim = wall = loop = 0.0
    for _ in range(runs):
        t0 = time.perf_counter()
        r = run_session(session, "diarc")
        wall += time.perf_counter() - t0
        loop += r.report["wall_s"]
        sim += r.report["duration_s"]
    return sim / loop, sim / wall


def numpy_plant_rate(session, sessions: int, cycles: int) -> float:
    """Simulated s per wall s of the plant alone, numpy across the batch (RK4 fast path)."""
    m = session.motor
    h = session.period_s / m.substeps
    x = np.zeros(sessions)
    v = np.zeros(sessions)
    minv = np.full(sessions, 1.0 / m.mass)
    b = np.full(sessions, m.viscous)
    af = np.full(sessions, m.coulomb)
    c = np.full(sessions, 10.0 + m.offset)
    inv = 1.0 / m.friction_velocity
    t0 = time.perf_counter()
    for _ in range(cycles):
        for _ in range(m.substeps):
            a1 = (c - b * v - af * np.tanh(v * inv)) * minv
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = (c - b * v2 - af * np.tanh(v2 * inv)) * minv
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = (c - b * v3 - af * np.tanh(v3 * inv)) * minv
            x4, v4 = x + h * v3, v + h * a3
            a4 = (c - b * v4 - af * np.tanh(v4 * inv)) * minv
            x = x + h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
            v = v + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
    wall = time.perf_counter() - t0
    return sessions * cycles * session.period_s / wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=1000)
    ap.add_argument("--scalar-runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="kernel threads (default: all numba has)")
    args = ap.parse_args()
    import numba

    from motor_twin.batch.engine import run_many

    session = load_session()
    if args.threads:
        numba.set_num_threads(args.threads)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
          f"kernel threads {numba.get_num_threads()}")
    t0 = time.perf_counter()
    run_many([(session, "diarc")] * 2)                       # compile or load the cached kernel
    print(f"kernel ready (compile or cache load + 2 sessions) in {time.perf_counter() - t0:.1f} s")

    before, before_call = scalar_rate(session, args.scalar_runs)
    print(f"scalar loop, before:  {before:8.1f} simulated s per wall s ({args.scalar_runs} default DIARC sessions; "
          f"{before_call:.1f} for the whole call with its report)")
    items = [(session, "diarc")] * args.sessions
    t0 = time.perf_counter()
    rows = run_many(items)
    wall = time.perf_counter() - t0
    sim = sum(session_duration(session) for _ in rows)
    batch = sim / wall
    after, after_call = scalar_rate(session, args.scalar_runs)
    print(f"scalar loop, after:   {after:8.1f} simulated s per wall s ({after_call:.1f} for the whole call)")
    scalar = 0.5 * (before + after)        # the loop alone: the scalar side's best figure
    print(f"batch engine:         {batch:8.1f} simulated s per wall s ({args.sessions} sessions, "
          f"{sim:.0f} simulated s in {wall:.2f} s wall)")
    print(f"ratio batch / scalar: {batch / scalar:8.1f} x   (target >= 20 x; scalar = mean of the loop "
          f"before and after)")
    print(f"aggregate:            {batch:8.1f} simulated s per wall s (target >= 1000)")
    cycles = 2000
    plant = numpy_plant_rate(session, args.sessions, cycles)
    print(f"numpy across {args.sessions} sessions, plant RK4 alone: {plant:8.1f} simulated s per wall s "
          f"({cycles} cycles; the compiled kernel runs plant + controller + estimator)")
    e = [r["e_rms_m"] for r in rows]
    if not all(math.isclose(x, e[0]) for x in e):
        print("warning: identical sessions gave different e_rms", file=sys.stderr)
        return 1
    return 0


def session_duration(session) -> float:
    from motor_twin.control.trajectory import default_trajectory, session_cycles

    return session_cycles(session, default_trajectory(session)) / session.rate_hz


if __name__ == "__main__":
    sys.exit(main())
