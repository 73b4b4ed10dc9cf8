#!/usr/bin/env python3
"""The recorder's per-cycle cost: ``Recorder.store`` alone, DIARC's shape (4 parameters, 4x4 Gamma).

    .venv/bin/python tools/bench_store.py

Prints ns per store for a run that fits one chunk (the buffers are the whole run) and for one
that spills chunks to the store on disk (the spills included), best of 5 each.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from motor_twin.telemetry import recorder as recorder_module  # noqa: E402
from motor_twin.telemetry.recorder import Recorder  # noqa: E402


class _Track:
    x, xd = 0.1, 0.2


class _Ctrl:                       # the fields store() reads, as a controller has them
    track = _Track
    z1 = z2 = u = dc_hat = eps = gamma_trace = excitation = adapting = 0.5
    theta = (1.0, 2.0, 3.0, 4.0)


def ns_per_store(cycles: int) -> tuple[float, int]:
    best, chunk = float("inf"), 0
    truth = (1.0, 2.0, 3.0, 4.0)
    for _ in range(5):
        rec = Recorder(cycles, ("a", "b", "c", "d"), covariance=[[1.0] * 4 for _ in range(4)])
        store = rec.store
        t0 = time.perf_counter_ns()
        for k in range(cycles):
            store(k, k * 5e-4, _Ctrl, 0.3, 9.0, truth)
        best = min(best, (time.perf_counter_ns() - t0) / cycles)
        getattr(rec, "close", lambda: None)()       # (a recorder from before chunks has neither)
        chunk = getattr(rec, "chunk", cycles)
    return best, chunk


def main() -> int:
    one = getattr(recorder_module, "CHUNK_CYCLES", 1 << 15)
    for cycles in (one, 4 * one):
        ns, chunk = ns_per_store(cycles)
        kind = "one buffer (in memory)" if chunk >= cycles else f"{cycles // chunk} chunks (spilled to disk)"
        print(f"{cycles:8d} cycles, {kind:<28} {ns:7.0f} ns per store")
    return 0


if __name__ == "__main__":
    sys.exit(main())
