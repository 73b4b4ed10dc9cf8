"""motor-twin sweep on a Dask cluster: a scheduler and two workers on 127.0.0.1 only.

The same sweep gives the same table as the local run (values are drawn per sample, not per
worker), also when a worker is killed in the middle: its unfinished batches are recomputed
by the other one, and no run is lost or written twice.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

distributed = pytest.importorskip("distributed")

from motor_twin.cli import main  # noqa: E402
from motor_twin.sweep.runner import execute  # noqa: E402
from motor_twin.sweep.spec import load_sweep  # noqa: E402

DASK = str(Path(sys.executable).parent / "dask")
LOOPBACK = "127.0.0.1"

SWEEP = """\
base: base.yaml
samples: 6
seed: 11
batch: 2
axes:
  motor.mass: {uniform: [2.0, 4.0]}
  motor.coulomb: {uniform: [3.0, 9.0]}
  controller.kind: [diarc, iarc]
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    port = _free_port()
    addr = f"tcp://{LOOPBACK}:{port}"
    log = open(tmp_path / "dask.log", "w")
    procs = [subprocess.Popen([DASK, "scheduler", "--host", LOOPBACK, "--port", str(port), "--no-dashboard"],
                              stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [DASK, "worker", addr, "--host", LOOPBACK, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                 "--no-dashboard", "--name", f"w{i}", "--local-directory", str(tmp_path / f"w{i}")],
                stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path))
        with distributed.Client(addr, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        yield addr, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


@pytest.fixture
def sweep_file(tmp_path):
    (tmp_path / "base.yaml").write_text("duration_s: 1.5\nmotor:\n  ripple: {amplitude: 2.5, period: 0.06}\n")
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    return path


def _rows(table):
    out = {}
    for r in table.drop(["engine"]).to_pylist():
        out[r["run"]] = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
    return out


def test_cluster_gives_the_same_table_as_the_local_run(cluster, sweep_file, tmp_path, capsys):
    addr, _ = cluster
    local, remote = tmp_path / "local.parquet", tmp_path / "remote.parquet"
    assert main(["sweep", str(sweep_file), "-o", str(local), "--no-progress"]) == 0
    assert main(["sweep", str(sweep_file), "-o", str(remote), "--cluster", addr, "--no-progress"]) == 0
    assert f"12 runs done on {addr}" in capsys.readouterr().out
    a, b = pq.read_table(local), pq.read_table(remote)
    assert a.num_rows == b.num_rows == 12
    assert _rows(a) == _rows(b)


def test_a_worker_killed_mid_sweep_loses_nothing_and_doubles_nothing(cluster, sweep_file, tmp_path):
    addr, workers = cluster
    sw = load_sweep(sweep_file)
    ref = execute(sw, str(tmp_path / "local.parquet"), progress=False)["table"]
    killed = []

    def kill_one(done):
        if not killed:                      # after the first finished batch: work is in flight
            os.kill(workers[0].pid, signal.SIGKILL)
            workers[0].wait(timeout=20)
            killed.append(time.monotonic())

    res = execute(sw, str(tmp_path / "remote.parquet"), cluster=addr, progress=False, on_batch=kill_one)
    assert killed and workers[0].poll() is not None and workers[1].poll() is None
    table = res["table"]
    runs = table.column("run").to_pylist()
    assert len(runs) == len(set(runs)) == 12 and not res["interrupted"]
    assert _rows(table) == _rows(ref)


def test_an_unreachable_scheduler_is_one_line_and_exit_2(sweep_file, tmp_path, capsys):
    port = _free_port()
    assert main(["sweep", str(sweep_file), "-o", str(tmp_path / "x.parquet"), "--cluster",
                 f"tcp://{LOOPBACK}:{port}", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"--cluster tcp://{LOOPBACK}:{port}: cannot reach a Dask scheduler there" in err
    assert err.count("\n") == 1
