"""motor-twin sweep on worker processes: every core used, the same table, interruption and a lost worker."""

from __future__ import annotations

import math
import multiprocessing
import os
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from motor_twin.cli import main
from motor_twin.sweep import local_pool
from motor_twin.sweep.runner import execute
from motor_twin.sweep.spec import load_sweep

# batches of 3 over 2 workers: shares of 2 and 1, a last batch of 1 (one share only), stick-slip
# friction on half the runs, a step disturbance and an error row among them
SWEEP = """\
base: base.yaml
samples: 2
seed: 11
batch: 3
axes:
  motor.mass: {uniform: [2.0, 4.0]}
  motor.friction_model: [smooth, stiction]
  controller.kind: [diarc, darc, pid]
  controller.bounds.mass: [[1.25, 4.25], [1.25, 3.0]]
"""


@pytest.fixture
def sweep_file(tmp_path):
    (tmp_path / "base.yaml").write_text(
        "duration_s: 0.6\nmotor:\n  disturbances: [{kind: step, at_s: 0.3, value: 5}]\n")
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    return path


def _cells(table):
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
            for row in table.to_pylist()]


def test_rows_from_worker_processes_equal_the_in_process_rows_cell_for_cell_in_order(sweep_file, tmp_path):
    sw = load_sweep(sweep_file)
    one = execute(sw, str(tmp_path / "one.parquet"), progress=False, workers=1)["table"]
    two = execute(sw, str(tmp_path / "two.parquet"), progress=False, workers=2)["table"]
    assert one.num_rows == two.num_rows == 2 * 2 * 3 * 2
    assert any(e for e in one.column("error").to_pylist())             # an error row among them
    assert one.schema == two.schema
    assert _cells(one) == _cells(two)


def test_the_batches_run_in_processes_other_than_the_command(sweep_file, tmp_path, monkeypatch):
    import motor_twin.sweep.runner as runner

    real = runner.run_batch_task
    seen = tmp_path / "pids"
    seen.mkdir()

    def where(items, threads=None, record=None):
        (seen / str(os.getpid())).touch()
        return real(items, threads, record)

    monkeypatch.setattr(runner, "run_batch_task", where)
    execute(load_sweep(sweep_file), str(tmp_path / "r.parquet"), progress=False, workers=2)
    pids = {int(p.name) for p in seen.iterdir()}
    assert os.getpid() not in pids and len(pids) == 2
    assert not multiprocessing.active_children()                        # and none left running


def test_interrupted_with_workers_keeps_the_finished_batches_and_ends_the_workers(sweep_file, tmp_path):
    sw = load_sweep(sweep_file)
    full = execute(sw, str(tmp_path / "full.parquet"), progress=False, workers=1)["table"]

    def stop_after_two(new):
        if new >= 6:
            raise KeyboardInterrupt

    part = tmp_path / "part.parquet"
    cut = execute(sw, str(part), progress=False, workers=2, on_batch=stop_after_two)
    assert cut["interrupted"] and cut["table"].num_rows == 6             # two batches of 3 kept
    assert not multiprocessing.active_children()
    rest = execute(sw, str(part), progress=False, workers=2)
    assert rest["new"] == 18 and rest["skipped"] == 6
    by_run = {r["run"]: r for r in _cells(rest["table"])}
    assert [by_run[r["run"]] for r in _cells(full)] == _cells(full)


def test_a_worker_killed_mid_sweep_is_one_line_exit_1_and_the_rerun_finishes(sweep_file, tmp_path, capsys,
                                                                             monkeypatch):
    import motor_twin.sweep.runner as runner

    real = runner.run_batch_task

    def killed_on_the_last_batch(items, threads=None, record=None):
        if any(rid == 23 for rid, _ in items):
            os._exit(9)                         # as the kernel's OOM killer would leave it
        return real(items, threads, record)

    monkeypatch.setattr(runner, "run_batch_task", killed_on_the_last_batch)
    out = tmp_path / "r.parquet"
    assert main(["sweep", str(sweep_file), "-o", str(out), "--no-progress", "--workers", "2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "worker process ended before finishing its runs" in err[0]
    assert "run the same command again" in err[0]
    kept = pq.read_table(out).num_rows
    assert kept < 24
    assert not multiprocessing.active_children()
    monkeypatch.setattr(runner, "run_batch_task", real)
    assert main(["sweep", str(sweep_file), "-o", str(out), "--no-progress", "--workers", "2"]) == 0
    assert pq.read_table(out).num_rows == 24


@pytest.mark.parametrize("words, message", [
    (["--workers", "0"], "argument --workers: expected a whole number of processes >= 1, got '0'"),
    (["--workers", "two"], "argument --workers: expected a whole number of processes >= 1, got 'two'"),
    (["--workers", "2", "--cluster", "tcp://127.0.0.1:8786"], "--workers: the processes of a cluster"),
])
def test_bad_workers_flag_is_one_line_naming_it_and_exit_2(sweep_file, tmp_path, capsys, words, message):
    assert main(["sweep", str(sweep_file), "-o", str(tmp_path / "r.parquet"), *words]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("motor-twin: error:") and message in err[-1]
    assert not (tmp_path / "r.parquet").exists()


def test_shares_are_contiguous_near_equal_and_cover_the_batch():
    items = list(range(7))
    assert local_pool.shares(items, 2) == [[0, 1, 2, 3], [4, 5, 6]]
    assert local_pool.shares(items, 3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert local_pool.shares([5], 4) == [[5]]


def test_the_last_shares_of_a_sweep_are_small_so_both_workers_finish_together():
    # 1000 sessions in batches of 250 on 2 workers: a worker that takes the last share while
    # the other has nothing left idles for that share's run, so the last shares must be a few
    # sessions, not half a batch; the first batches stay one half each (few kernel calls)
    batches = [list(range(i, i + 250)) for i in range(0, 1000, 250)]
    plan = local_pool.share_plan(batches, 2)
    assert [run for parts in plan for part in parts for run in part] == list(range(1000))
    assert all(sum(parts, []) == items for parts, items in zip(plan, batches))
    assert plan[0] == local_pool.shares(batches[0], 2)
    sizes = [len(part) for part in plan[-1]]
    assert max(sizes[-4:]) <= local_pool.SMALLEST_SHARE
    assert sizes == sorted(sizes, reverse=True)
    # a sweep smaller than the workers' parts of one batch: still one share per worker
    assert local_pool.share_plan([[0, 1, 2]], 2) == [[[0, 1], [2]]]


def test_a_sweep_run_in_the_kernel_imports_neither_the_bus_path_nor_what_it_does_not_use(sweep_file, tmp_path):
    # what a worker runs (the in-process path runs the same batches): the scalar loop's bus
    # path (python-can, canopen), Parquet's dataset layer, the health store without --health
    # each cost a sweep's start a part of a second, in the command and in every worker
    (tmp_path / "kernel.yaml").write_text("base: base.yaml\nsamples: 3\nseed: 2\n"
                                          "axes:\n  motor.mass: {uniform: [2.0, 4.0]}\n")
    code = ("import sys\nfrom motor_twin.cli import main\n"
            f"rc = main(['sweep', {str(tmp_path / 'kernel.yaml')!r}, '-o', {str(tmp_path / 'k.parquet')!r}, "
            "'--no-progress', '--workers', '1'])\n"
            "print(rc, sorted(m for m in ('motor_twin.runtime.session', 'can', 'canopen', 'pyarrow.dataset', "
            "'motor_twin.health.store') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "0 []"
