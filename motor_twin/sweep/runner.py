"""Run a sweep: batches of sessions, locally or on a Dask cluster, into one Parquet table.

One row per run (``table_schema``). Batches are the unit of work: on this machine each batch
is shared among worker processes, one per core (``local_pool``; with one core, or
``workers=1``, the batch kernel runs it in this process); with
``cluster`` each batch is one Dask task on the scheduler at that address. A batch's rows
are written when it has finished, never before, so Ctrl-C keeps every finished batch, a
worker that dies takes nothing with it (the scheduler recomputes its unfinished tasks on
another worker, and a task's rows are written once, when its result arrives), and a rerun
skips the runs already in the table. The values of a run come from the sweep alone
(``spec.Axis.draw``): the same sweep gives the same table wherever it runs.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from motor_twin.batch.engine import row_columns
from motor_twin.config import ConfigError
from motor_twin.sweep.local_pool import WorkerLost, available_cores, run_batches
from motor_twin.sweep.spec import Sweep, SweepError, cell

DIGEST_KEY = b"motor_twin.sweep.digest"


def axis_type(axis) -> pa.DataType:
    if axis.kind in ("uniform", "loguniform"):
        return pa.float64()
    if axis.kind == "randint":
        return pa.int64()
    vals = [cell(v) for v in axis.values]
    if all(isinstance(v, bool) for v in vals):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.float64()
    return pa.string()


def table_schema(sweep: Sweep) -> pa.Schema:
    fields = [pa.field("run", pa.int64()), pa.field("sample", pa.int64())]
    for a in sweep.axes:
        fields.append(pa.field(a.key, axis_type(a)))
    for c in row_columns():
        if c in ("controller", "engine"):
            fields.append(pa.field(c, pa.string()))
        elif c in ("t1_within_bound", "t1ap_within_bound", "t1_covered", "t1ap_region_closes",
                   "pe_persistently_exciting"):
            fields.append(pa.field(c, pa.bool_()))
        elif c in ("pe_weakest_direction", "pe_weak_directions", "t1_not_covered_because", "pe_online_uninformed"):
            fields.append(pa.field(c, pa.string()))
        else:
            fields.append(pa.field(c, pa.float64()))
    fields.append(pa.field("error", pa.string()))
    return pa.schema(fields, metadata={DIGEST_KEY: sweep.digest.encode()})


def _as_cell(v, typ):
    v = cell(v)
    if v is None:
        return None
    if pa.types.is_string(typ):
        return v if isinstance(v, str) else str(v)
    if pa.types.is_floating(typ):
        return float(v)
    return v


def run_batch_task(items, threads: int | None = None, record=None) -> list[dict]:
    """The work of one batch: ``[(run id, session or error text)]`` -> rows (picklable, for Dask).
    ``record(session, kind, output)``: each run's health record from its own output (the
    kernel's row or the scalar run), in its row as ``record`` (None: no record)."""
    from motor_twin.batch.engine import run_many

    good = [(rid, s) for rid, s in items if not isinstance(s, str)]
    raw: list | None = [] if record is not None else None
    rows = dict(zip([rid for rid, _ in good],
                    run_many([(s, s.controller.kind) for _, s in good], threads=threads, raw=raw,
                             scalar=_scalar_run))) if good else {}
    records = {rid: record(s, s.controller.kind, out) for (rid, s), out in zip(good, raw)} if raw is not None else {}
    out = []
    for rid, s in items:
        if isinstance(s, str):
            out.append({"run": rid, "error": s})
        else:
            out.append({"run": rid, **rows[rid], "error": None, **({"record": records[rid]} if records else {})})
    return out


def _scalar_run(session, kind):
    """The scalar reference loop for a session the kernel does not run. Imported on its
    first use: it brings the bus path (drivers, python-can, canopen: most of a second), which
    a worker whose sessions all run in the kernel never needs."""
    from motor_twin.runtime.session import run_session

    return run_session(session, kind)


def _read(path: str) -> pa.Table:
    """The table of one Parquet file (``ParquetFile``: ``pq.read_table`` would import the
    dataset layer, about half a second of a sweep's start, to read a single file)."""
    with pq.ParquetFile(path) as f:
        return f.read()


def existing(path: str, sweep: Sweep) -> pa.Table | None:
    """The table already at ``path`` when it holds this very sweep; else an error (or None)."""
    if not os.path.exists(path):
        return None
    try:
        table = _read(path)
    except (pa.ArrowException, OSError) as exc:
        raise SweepError(f"-o {path}: exists but is not a readable Parquet table ({exc}); "
                         f"choose another file or remove it") from None
    digest = (table.schema.metadata or {}).get(DIGEST_KEY, b"").decode()
    if digest != sweep.digest:
        raise SweepError(f"-o {path}: holds the results of another sweep (or of this one with other "
                         f"settings); choose another file or remove it")
    return table


class Progress:
    """One line on a terminal: runs done, rate, time left. Silent when stderr is not a tty."""

    def __init__(self, total: int, done: int, stream=sys.stderr):
        self.total, self.start_done, self.done = total, done, done
        self.t0 = time.perf_counter()
        self.stream = stream
        self.live = hasattr(stream, "isatty") and stream.isatty()
        self.show()

    def add(self, n: int) -> None:
        self.done += n
        self.show()

    def show(self) -> None:
        if not self.live:
            return
        dt = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / dt if dt > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        width = 30
        fill = int(width * self.done / max(1, self.total))
        eta = f"{int(left // 60)}m{int(left % 60):02d}s" if left == left else "--"
        self.stream.write(f"\rsweep [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} runs "
                          f"{rate:6.1f} runs/s  left {eta}   ")
        self.stream.flush()

    def close(self) -> None:
        if self.live:
            self.stream.write("\n")
            self.stream.flush()


def execute(sweep: Sweep, out_path: str, cluster: str | None = None, progress=True,
            on_batch=None, record=None, on_rows=None, workers: int | None = None) -> dict:
    """Run what is not yet in ``out_path``; returns {"table", "new", "total", "interrupted",
    "skipped", "scalar"} ("scalar": why runs went to the scalar loop -> how many).
    ``record``: see ``run_batch_task``; ``on_rows(rows)``: each batch's rows once its table
    part is written (a health store takes their records there); ``workers``: processes on
    this machine (default: the cores this process may use; 1: all in this process)."""
    schema = table_schema(sweep)
    old = existing(out_path, sweep)
    done = set(old.column("run").to_pylist()) if old is not None else set()
    runs = sweep.runs()
    todo = [r for r in runs if r.run not in done]
    by_id = {r.run: r for r in runs}
    scalar_reasons: dict = {}
    batches = _batches(sweep, todo, scalar_reasons)
    tmp = f"{out_path}.partial"
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    writer = pq.ParquetWriter(tmp, schema)
    new = 0
    interrupted = False
    bar = Progress(len(runs), len(done)) if progress else None
    results = _results(batches, cluster, record, available_cores() if workers is None else workers)
    try:
        if old is not None and old.num_rows:
            writer.write_table(old.cast(schema))
        for rows in results:
            writer.write_table(_to_table(rows, by_id, sweep, schema))
            if on_rows:
                on_rows(rows)
            new += len(rows)
            if bar:
                bar.add(len(rows))
            if on_batch:
                on_batch(new)
    except KeyboardInterrupt:
        interrupted = True
    except WorkerLost as exc:
        raise WorkerLost(f"{exc}; {len(done) + new} of {len(runs)} runs kept in {out_path}: run the same "
                         f"command again to finish") from None
    finally:
        results.close()                 # ends any worker processes still running
        if bar:
            bar.close()
        writer.close()
        os.replace(tmp, out_path)
    return {"table": _read(out_path), "new": new, "total": len(runs), "interrupted": interrupted,
            "skipped": len(done), "scalar": scalar_reasons}


def _batches(sweep: Sweep, todo, scalar_reasons: dict | None = None) -> list[list]:
    """Sessions resolved here (so every worker gets plain data), grouped: kernel-supported
    sessions in batches of ``sweep.batch``, scalar-loop ones in small batches of their own.
    ``scalar_reasons``: filled with why each scalar-loop session is not in the kernel -> count."""
    from motor_twin.batch.pack import supported

    fast, slow = [], []
    for r in todo:
        try:
            s = sweep.session(r.values)
        except ConfigError as exc:
            slow.append((r.run, str(exc)))
            continue
        why = supported(s, s.controller.kind)
        if why is None:
            fast.append((r.run, s))
        else:
            slow.append((r.run, s))
            if scalar_reasons is not None:
                scalar_reasons[why] = scalar_reasons.get(why, 0) + 1
    out = [fast[i:i + sweep.batch] for i in range(0, len(fast), sweep.batch)]
    out += [slow[i:i + 4] for i in range(0, len(slow), 4)]
    return out


def _results(batches, cluster, record=None, workers=1):
    if not batches:
        return
    if cluster is None and workers > 1 and sum(len(items) for items in batches) > 1:
        yield from run_batches(run_batch_task, batches, workers, record)
        return
    if cluster is None:
        for items in batches:
            yield run_batch_task(items) if record is None else run_batch_task(items, None, record)
        return
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--cluster: the Dask client is not installed; pip install 'motor-twin[cluster]' "
                         "(distributed), on this machine and on the workers") from None
    try:
        client = Client(cluster, timeout="5s")
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"--cluster {cluster}: cannot reach a Dask scheduler there ({exc})") from None
    futures = []
    try:
        extra = () if record is None else (record,)
        futures = [client.submit(run_batch_task, items, 1, *extra, pure=False) for items in batches]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        for f in futures:
            f.cancel()
        client.close()


def _to_table(rows, by_id, sweep, schema) -> pa.Table:
    cols = {f.name: [] for f in schema}
    types = {f.name: f.type for f in schema}
    for row in rows:
        r = by_id[row["run"]]
        full = {"run": r.run, "sample": r.sample, **{k: r.values[k] for k in sweep.keys}}
        for k, v in row.items():
            if k != "run":
                full[k] = v
        for name in cols:
            v = full.get(name)
            if name in sweep.keys:
                v = _as_cell(v, types[name])
            elif isinstance(v, float) and pa.types.is_boolean(types[name]):
                v = None
            cols[name].append(v)
    return pa.table({k: pa.array(v, type=types[k]) for k, v in cols.items()}, schema=schema)
