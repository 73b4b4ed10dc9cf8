"""Export the per-cycle signals of recorded runs as CSV or Parquet (long format: one row
per run and cycle, a ``run`` column telling the runs apart). Every column name ends in
its unit (``z1_m``, ``estimate_mass_kg``); the parameters' bounds are columns beside their
estimate and truth; the Parquet schema also carries each column's unit as field metadata
(``unit``)."""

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
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    names, tables = _columns(runs)
    units: dict[str, str] = {}
    for r in runs:
        units.update({n: u for n, (u, _) in r.columns().items()})
    fields = [pa.field("source", pa.string(), metadata={"unit": ""}), pa.field("run", pa.string(), metadata={"unit": ""})]
    fields += [pa.field(c, pa.int64() if c == "cycle" else pa.float64(), metadata={"unit": units.get(c, "")})
               for c in names]
    schema = pa.schema(fields, metadata={"motor_twin.units": json.dumps({c: units.get(c, "") for c in names})})
    parts = []
    for run, t in zip(runs, tables):
        n = len(run.cycle)
        data = [pa.array([run.source] * n), pa.array([run.label] * n)]
        data += [pa.array(t.get(c, np.full(n, np.nan))) for c in names]
        parts.append(pa.Table.from_arrays(data, schema=schema))
    pq.write_table(pa.concat_tables(parts), path)
