"""Export the per-cycle signals of recorded runs as CSV or Parquet (long format: one row
per run and cycle, a ``run`` column telling the runs apart). Every column name ends in
its unit (``z1_m``, ``estimate_mass_kg``); the parameters' bounds are columns beside their
estimate and truth; the Parquet schema also carries each column's unit as field metadata
(``unit``)."""

from __future__ import annotations

import csv

import numpy as np


def _names(runs) -> list[str]:
    names: list[str] = []
    for r in runs:
        names.extend(n for n in r.units() if n not in names)
    return names


def write_csv(path: str, runs) -> None:
    """Row by row, a chunk of rows at a time (a long run is never whole in memory)."""
    names = _names(runs)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["source", "run", *names])
        for run in runs:
            for t in run.table_chunks():
                n = len(t["cycle"])
                cols = [t.get(c, np.full(n, np.nan)) for c in names]
                # repr of a float round-trips exactly: the CSV holds the recorded values
                for i in range(n):
                    w.writerow([run.source, run.label, *(repr(c[i].item()) for c in cols)])


def write_parquet(path: str, runs) -> None:
    """One row group per chunk of rows (a long run is never whole in memory)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    names = _names(runs)
    units: dict[str, str] = {}
    for r in runs:
        units.update(r.units())
    fields = [pa.field("source", pa.string(), metadata={"unit": ""}), pa.field("run", pa.string(), metadata={"unit": ""})]
    fields += [pa.field(c, pa.int64() if c == "cycle" else pa.float64(), metadata={"unit": units.get(c, "")})
               for c in names]
    schema = pa.schema(fields, metadata={"motor_twin.units": json.dumps({c: units.get(c, "") for c in names})})
    with pq.ParquetWriter(path, schema) as writer:
        for run in runs:
            for t in run.table_chunks():
                n = len(t["cycle"])
                data = [pa.array([run.source] * n), pa.array([run.label] * n)]
                data += [pa.array(t.get(c, np.full(n, np.nan))) for c in names]
                writer.write_table(pa.Table.from_arrays(data, schema=schema))
