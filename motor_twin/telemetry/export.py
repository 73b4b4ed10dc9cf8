"""Export the per-cycle signals of recorded runs as CSV or Parquet (long format: one row
per run and cycle, a ``run`` column telling the runs apart)."""

from __future__ import annotations

import csv

import numpy as np


def _columns(runs) -> tuple[list[str], list[dict[str, np.ndarray]]]:
    tables = [r.table() for r in runs]
    names: list[str] = []
    for t in tables:
        names.extend(n for n in t if n not in names)
    return names, tables


def write_csv(path: str, runs) -> None:
    names, tables = _columns(runs)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["source", "run", *names])
        for run, t in zip(runs, tables):
            n = len(run.cycle)
            cols = [t.get(c, np.full(n, np.nan)) for c in names]
            # repr of a float round-trips exactly: the CSV holds the recorded values
            for i in range(n):
                w.writerow([run.source, run.label, *(repr(c[i].item()) for c in cols)])


def write_parquet(path: str, runs) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    names, tables = _columns(runs)
    parts = []
    for run, t in zip(runs, tables):
        n = len(run.cycle)
        data = {"source": pa.array([run.source] * n), "run": pa.array([run.label] * n)}
        data.update({c: pa.array(t.get(c, np.full(n, np.nan))) for c in names})
        parts.append(pa.table(data))
    pq.write_table(pa.concat_tables(parts), path)
