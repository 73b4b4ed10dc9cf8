#!/usr/bin/env python3
"""Benchmark of the general design: one-off derivation time and control-step timing at 2 kHz.

    .venv/bin/python tools/bench_general.py [--cycles N]

Prints, for the hand-written n = 2 DIARC, the derived n = 2 DIARC and the derived n = 3
DIARC (electrical motor), the p50 / p99 / max compute time of ``step`` measured in a
closed loop on the twin (the session's own timing method), and the time to derive
(sympy, Lemma 2) and compile (lambdify: law, estimator rows; the written-out LS step)
each design when the system is loaded.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from drivers.direct import DirectDrive  # noqa: E402
from motor_twin.config import load_session  # noqa: E402
from motor_twin.control.general.build import gains  # noqa: E402
from motor_twin.control.general.derive import compile_design, derive  # noqa: E402
from motor_twin.control.general.motors import motor_system  # noqa: E402
from motor_twin.control.general.rls import compile_rls  # noqa: E402
from motor_twin.control.general.sampled import sampled_rows  # noqa: E402
from motor_twin.control.registry import build_controller  # noqa: E402
from motor_twin.runtime.drives import build_plant
from motor_twin.control.trajectory import default_trajectory  # noqa: E402


def step_times_us(session, cycles):
    ctrl = build_controller(session, default_trajectory(session))
    drive = DirectDrive(build_plant(session), session.period_s)
    out = np.empty(cycles)
    clock = time.perf_counter_ns
    for k in range(cycles):
        t = k * session.period_s
        x, f = drive.read(t)
        c0 = clock()
        u = ctrl.step(t, x, f)
        out[k] = (clock() - c0) * 1e-3
        drive.write(u)
    return out


def derivation_s(session):
    from sympy.core.cache import clear_cache

    clear_cache()                       # a cold derivation, as at load
    system = motor_system(session)
    t0 = time.perf_counter()
    d = derive(system)
    t1 = time.perf_counter()
    k, ks, _, _ = gains(session)
    compiled = compile_design(d, k, ks, with_direct=False)
    rows = sampled_rows(compiled, session.period_s)        # the estimator's rows, compiled at build
    compile_rls(len(d.theta), rows.entries, blocks=True)    # and its written-out LS step
    return t1 - t0, time.perf_counter() - t1


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=17867, help="closed-loop cycles per design")
    args = ap.parse_args()
    cases = [("hand-written n=2 DIARC", load_session(None), None),
             ("derived     n=2 DIARC", load_session(None, ["controller.design=general"]), True),
             ("derived     n=3 DIARC", load_session("configs/electrical.yaml"), True)]
    loads = {name: derivation_s(s) for name, s, derived in cases if derived}   # before any warm-up
    print(f"{'design':<24} {'p50 us':>8} {'p99 us':>8} {'max us':>8}  derive s  compile s")
    for name, session, derived in cases:
        times = step_times_us(session, args.cycles)
        row = (f"{name:<24} {np.percentile(times, 50):8.1f} {np.percentile(times, 99):8.1f} "
               f"{times.max():8.1f}")
        if derived:
            d_s, c_s = loads[name]
            row += f"  {d_s:8.3f}  {c_s:9.3f}"
        else:
            row += f"  {'-':>8}  {'-':>9}"
        print(row)
    print(f"period at {cases[0][1].rate_hz:g} Hz: {1e6 / cases[0][1].rate_hz:.0f} us; "
          f"{args.cycles} cycles each (point-to-point, 5 cycles)")


if __name__ == "__main__":
    main()
