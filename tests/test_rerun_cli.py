"""The command line: --rerun modes, inspect, and one clear line (exit 2) for bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from motor_twin.config import ConfigError, load_session, parse_rerun_modes


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "motor_twin.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def test_modes_parse_to_sinks():
    modes = parse_rerun_modes(["save=out/a.rrd", "connect", "connect=rerun+http://127.0.0.1:9999/proxy", "spawn"])
    assert [(m.kind, m.target) for m in modes] == [
        ("save", "out/a.rrd"), ("connect", "rerun+http://127.0.0.1:9876/proxy"),
        ("connect", "rerun+http://127.0.0.1:9999/proxy"), ("spawn", "")]
    assert parse_rerun_modes(("off",)) == ()


@pytest.mark.parametrize("value, fragment", [
    ("[view]", "telemetry.rerun[0]: 'view' is not a Rerun mode; choose from off, spawn"),
    ("[save=run.txt]", "telemetry.rerun[0]: 'save=run.txt': the recording path must end in .rrd"),
    ("[connect=http://host:9876]", "telemetry.rerun[0]: 'connect=http://host:9876': the viewer URL must look like"),
    ("[off, spawn]", "telemetry.rerun: 'off' cannot be combined with other modes"),
    ("[save=a.rrd, save=a.rrd]", "telemetry.rerun: save=a.rrd is given twice"),
])
def test_bad_modes_in_a_session_name_the_key(value, fragment):
    with pytest.raises(ConfigError) as err:
        load_session(None, [f"telemetry.rerun={value}"])
    assert fragment in str(err.value)


def test_run_saves_and_inspect_prints_the_same_table_and_report(tmp_path):
    run = cli("run", "--set", "duration_s=1", "--rerun", "save=run.rrd", "--report", "run.json", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "recording written to run.rrd" in run.stdout
    ins = cli("inspect", "run.rrd", "--report", "inspect.json", "--csv", "run.csv", cwd=tmp_path)
    assert ins.returncode == 0, ins.stderr
    from terminal import assert_within_columns
    assert_within_columns(run.stdout + ins.stdout, Path(sys.executable).parent)
    assert "run.rrd: diarc at 2000 Hz, 2000 cycles (1 s)" in ins.stdout
    table = [line for line in run.stdout.splitlines() if line.startswith("diarc ")]
    assert table and table[0] in ins.stdout          # the same metrics row, digit for digit
    from rerun_helpers import assert_same_report
    assert_same_report(json.loads((tmp_path / "inspect.json").read_text()),
                       json.loads((tmp_path / "run.json").read_text()))
    assert (tmp_path / "run.csv").read_text().startswith("source,run,cycle,t_s,position_m")


def test_compare_records_each_controller_and_inspect_shows_two_files_side_by_side(tmp_path):
    cmp_ = cli("compare", "--set", "duration_s=0.5", "--controllers", "diarc,pid", "--rerun", "save=cmp.rrd",
               cwd=tmp_path)
    assert cmp_.returncode == 0, cmp_.stderr
    assert cli("run", "--set", "duration_s=0.5", "--rerun", "save=one.rrd", cwd=tmp_path).returncode == 0
    ins = cli("inspect", "cmp.rrd", "one.rrd", cwd=tmp_path)
    assert ins.returncode == 0, ins.stderr
    rows = [line.split()[0] for line in ins.stdout.splitlines() if ":" in line.split(" ")[0] and
            not line.startswith(("cmp.rrd", "one.rrd"))]
    assert rows[:3] == ["cmp:diarc", "cmp:pid", "one:diarc"]


@pytest.mark.parametrize("make, fragment", [
    (lambda p: p.write_text("hello\n" * 50), "not a Rerun recording"),
    (lambda p: None, "no such file"),
    (lambda p: p.write_bytes(b""), "not a Rerun recording"),
])
def test_inspect_bad_input_is_one_line_exit_2(tmp_path, make, fragment):
    path = tmp_path / "x.rrd"
    make(path)
    res = cli("inspect", str(path))
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert res.stderr.startswith("motor-twin: error: ") and fragment in res.stderr


def test_inspect_truncated_recording_is_one_line_exit_2(tmp_path):
    assert cli("run", "--set", "duration_s=0.5", "--rerun", "save=r.rrd", cwd=tmp_path).returncode == 0
    data = (tmp_path / "r.rrd").read_bytes()
    (tmp_path / "cut.rrd").write_bytes(data[: len(data) * 2 // 3])
    res = cli("inspect", "cut.rrd", cwd=tmp_path)
    assert res.returncode == 2 and "truncated" in res.stderr and res.stderr.count("\n") == 1


def test_run_with_a_bad_mode_or_missing_directory_is_exit_2(tmp_path):
    res = cli("run", "--rerun", "bogus")
    assert res.returncode == 2 and "--rerun[0]" not in res.stderr and "'bogus' is not a Rerun mode" in res.stderr
    res = cli("run", "--set", "duration_s=0.1", "--rerun", f"save={tmp_path}/no/such/dir/r.rrd")
    assert res.returncode == 2 and "does not exist" in res.stderr and "Traceback" not in res.stderr
