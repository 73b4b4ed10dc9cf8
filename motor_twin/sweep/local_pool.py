"""A sweep's batches on worker processes of this machine, one per core, rows in order.

The Python work of a session (packing it into the kernel's arrays, its result row: metrics,
excitation) runs under one interpreter lock, so threads inside the kernel leave a core idle
for that part of every batch. Forked workers run whole shares of a batch instead, each with
the serial kernel on its own core: packing, kernel and rows all in parallel. They are forked
after the sessions are built, the modules imported and the serial kernel loaded, so a worker
starts in milliseconds with the batches and the kernel's machine code already in its memory
(nothing but row dicts crosses a pipe).

Each batch is cut into contiguous shares, at most one worker's part of it (``share_plan``),
and the workers take the shares from one queue in order. Over the sweep's last sessions the
shares shrink (each a fraction of what is left, down to a few sessions), so that the workers
run out of work at about the same time even where sessions differ in cost (stick-slip
friction, controllers): no core waits idle while another runs a long last share. A batch's
rows come back in its own order, and a batch is handed on only when all of its shares are
done: the table, the progress and an interruption see the same batches as the in-process
path, with the same rows cell for cell.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

_SHARES: list = []          # (task, items, record) of every share; set before the fork, read by the workers


class WorkerLost(RuntimeError):
    """A worker process ended without finishing its share (killed, out of memory)."""


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, as a CPU set or taskset leaves it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                  # no affinity call on this platform
        return max(1, os.cpu_count() or 1)


def shares(items: list, workers: int) -> list[list]:
    """``items`` cut into at most ``workers`` contiguous, near-equal, non-empty shares."""
    n = len(items)
    k = max(1, min(workers, n))
    base, extra = divmod(n, k)
    out, start = [], 0
    for i in range(k):
        size = base + (1 if i < extra else 0)
        out.append(items[start:start + size])
        start += size
    return out


SMALLEST_SHARE = 4          # sessions: a share's own cost (packing, one kernel call, pickled rows) stays small


def share_plan(batches: list[list], workers: int, smallest: int = SMALLEST_SHARE) -> list[list[list]]:
    """Each batch cut into contiguous shares for ``workers`` processes that take them from
    one queue in order: a share is at most one worker's part of its batch (``shares``), and at
    most 1 / (2 ``workers``) of the sessions still left in the sweep, though not below
    ``smallest`` -- so the shares shrink over the last batches and the last ones are small."""
    left = sum(len(items) for items in batches)
    plan = []
    for items in batches:
        cap = max(1, -(-len(items) // max(1, workers)))
        parts, start = [], 0
        while start < len(items):
            size = min(cap, max(smallest, -(-left // (2 * max(1, workers)))), len(items) - start)
            parts.append(items[start:start + size])
            start += size
            left -= size
        plan.append(parts)
    return plan


def _worker_start() -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it (it keeps the
    # finished batches and ends the workers); a worker's SIGTERM ends it at once
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_share(index: int) -> list[dict]:
    task, items, record = _SHARES[index]
    return task(items, 1) if record is None else task(items, 1, record)


def _load_kernel(batches) -> None:
    """The serial kernel compiled or loaded from the cache here, before the fork, so that the
    workers share its machine code instead of each loading it again."""
    from motor_twin.batch.pack import Packed, runs_derived, supported

    for items in batches:
        for _, s in items:
            if not isinstance(s, str) and supported(s, s.controller.kind) is None and not runs_derived(
                    s, s.controller.kind):
                import numba

                packed = Packed([(s, s.controller.kind)])
                packed.kernel(serial=True).compile(tuple(numba.typeof(a) for a in packed.arguments()))
                return


def run_batches(task, batches: list[list], workers: int, record=None):
    """Yield each batch's rows, ``task(items, threads, record)`` (``runner.run_batch_task``),
    batch by batch in order, computed on ``workers`` forked processes."""
    global _SHARES
    _load_kernel(batches)
    plan = share_plan(batches, workers)
    _SHARES = [(task, part, record) for parts in plan for part in parts]
    ctx = multiprocessing.get_context("fork")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(_SHARES)), mp_context=ctx,
                               initializer=_worker_start)
    finished = False
    try:
        futures = [pool.submit(_run_share, i) for i in range(len(_SHARES))]
        at = 0
        for parts in plan:
            rows: list[dict] = []
            for fut in futures[at:at + len(parts)]:
                rows.extend(fut.result())
            at += len(parts)
            yield rows
        finished = True
    except BrokenProcessPool:
        raise WorkerLost("a sweep worker process ended before finishing its runs (killed, or out "
                         "of memory)") from None
    finally:
        _SHARES = []
        if finished:
            pool.shutdown(wait=True)
        else:                               # interrupted or failed: the unfinished work is dropped
            # the executor has no terminate(); its processes are the only handle on a running share
            procs = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
            for proc in procs:
                proc.join()
