"""motor-twin sweep as a process of its own ends without the interpreter's teardown: every
output must be whole when it does (the table, the report, what it printed to a pipe)."""

from __future__ import annotations

import os
import subprocess
import sys

import pyarrow.parquet as pq

SWEEP = """\
base: base.yaml
samples: 2
seed: 5
axes:
  controller.kind: [diarc, pid]
  motor.mass: {uniform: [2.0, 4.0]}
"""


def _sweep(tmp_path, *extra):
    cmd = [sys.executable, "-m", "motor_twin.cli", "sweep", str(tmp_path / "sweep.yaml"),
           "-o", str(tmp_path / "out.parquet"), "--no-progress", *extra]
    # stdout is a pipe, so block-buffered (unless PYTHONUNBUFFERED says otherwise, so it is
    # dropped): what is not flushed before the process ends is lost
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)


def test_a_sweep_process_leaves_its_table_report_and_printed_summary_whole(tmp_path):
    (tmp_path / "base.yaml").write_text("duration_s: 0.4\n")
    (tmp_path / "sweep.yaml").write_text(SWEEP)
    done = _sweep(tmp_path, "--report", str(tmp_path / "sweep.html"), "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert "4 runs done on this machine, 0 already in" in done.stdout
    assert f"report written to {tmp_path / 'sweep.html'}" in done.stdout
    assert done.stdout.endswith("\n")
    table = pq.read_table(tmp_path / "out.parquet")
    assert table.num_rows == 4
    assert sorted(table.column("run").to_pylist()) == [0, 1, 2, 3]
    assert all(e is None for e in table.column("error").to_pylist())
    assert not (tmp_path / "out.parquet.partial").exists()
    assert (tmp_path / "sweep.html").read_text(encoding="utf-8").rstrip().endswith("</html>")
    # the same command again finds every run in the table it left
    again = _sweep(tmp_path, "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert "0 runs done on this machine, 4 already in" in again.stdout
    # cell for cell (repr: NaN cells, such as PID's estimates, compare equal so)
    assert repr(pq.read_table(tmp_path / "out.parquet").to_pylist()) == repr(table.to_pylist())
