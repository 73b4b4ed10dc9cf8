import pytest
"""The motor-twin command as a user runs it: tables, report JSON, check."""

import json
from pathlib import Path

from motor_twin.cli import main

from terminal import assert_within_columns

REPORT_KEYS = {"controller", "rate_hz", "duration_s", "metrics", "parameters", "loop", "wall_s"}
METRIC_KEYS = {"e_max_m", "e_final_max_m", "e_rms_m", "u_rms", "c_u"}


def test_run_writes_the_documented_report(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "--set", "duration_s=1", "--report", str(out)]) == 0
    table = capsys.readouterr().out
    assert "diarc" in table and "e_rms um" in table and "simulated s per wall s" in table
    assert_within_columns(table, out)
    r = json.loads(out.read_text())
    assert REPORT_KEYS <= set(r) and METRIC_KEYS <= set(r["metrics"])
    assert set(r["parameters"]) == {"names", "true", "final", "error_pct"}
    assert r["parameters"]["names"] == ["mass", "viscous", "coulomb", "offset"]
    assert {"cycles", "compute_p50_us", "compute_p99_us"} <= set(r["loop"])
    assert r["loop"]["cycles"] == 2000 and r["duration_s"] == 1.0


def test_compare_runs_each_controller_on_the_same_scenario(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main(["compare", "--set", "duration_s=1", "--controllers", "diarc,pid", "--report", str(out)]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["controller"] for r in runs] == ["diarc", "pid"]
    assert runs[1]["parameters"] is None
    text = capsys.readouterr().out
    assert_within_columns(text, out)
    lines = text.splitlines()
    assert lines[2].startswith("diarc") and lines[3].startswith("pid")


def test_check_prints_resolved_values_with_units(capsys):
    path = Path(__file__).parent.parent / "configs" / "disturbed.yaml"
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "motor.ripple.amplitude [N]" in out and "2.5" in out
    assert "motor.disturbances[0].at_s [s]" in out
    assert out.rstrip().endswith(f"{path}: valid")


def test_check_reads_the_csv_trajectory_and_refuses_a_gap(tmp_path, capsys):
    (tmp_path / "t.csv").write_text("0,0\n0.01,0\n0.02,0\n0.09,0\n0.10,0\n")
    (tmp_path / "s.yaml").write_text("trajectory: {kind: csv, file: t.csv}\n")
    assert main(["check", str(tmp_path / "s.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("motor-twin: error: ") and "t.csv: gap of 0.07 s" in err


def test_a_report_path_in_a_missing_directory_is_refused_before_the_run(tmp_path, capsys):
    assert main(["run", "--report", str(tmp_path / "nope" / "r.json")]) == 2
    err = capsys.readouterr()
    assert "--report" in err.err and "does not exist" in err.err
    assert "e_rms" not in err.out                      # refused before the session ran


@pytest.mark.parametrize("argv, expect", [
    (["run", "--in-process", "--report", "{d}"], "--report {d}: is a directory; give a file name"),
    (["run", "--in-process", "--report", "{f}/r.json"], "--report {f}/r.json: {f} is not a directory"),
    (["compare", "--report", "{d}"], "--report {d}: is a directory"),
    (["run", "--in-process", "--rerun", "save={d}.rrd"], "save={d}.rrd: is a directory; give a file name"),
])
def test_an_output_path_that_cannot_be_a_file_is_refused_before_the_run(tmp_path, capsys, argv, expect):
    d, f = tmp_path / "adir", tmp_path / "afile"
    d.mkdir()
    (tmp_path / "adir.rrd").mkdir()
    f.write_text("x")
    argv = [a.format(d=d, f=f) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr()
    assert err.err.startswith("motor-twin: error: ") and expect.format(d=d, f=f) in err.err
    assert len(err.err.strip().splitlines()) == 1 and "e_rms" not in err.out


def test_an_output_that_fails_while_written_is_one_line_after_the_printed_results(tmp_path, capsys, monkeypatch):
    from pathlib import Path

    def refuse(self, *a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", refuse)
    # a failed write, not bad input (the path was checked before the run): exit 1
    assert main(["run", "--in-process", "--set", "duration_s=0.05", "--report", str(tmp_path / "r.json")]) == 1
    err = capsys.readouterr()
    assert "e_rms" in err.out                                   # the results were printed first
    assert err.err.strip() == ("motor-twin: error: writing the outputs failed (No space left on device); "
                               f"incomplete: {tmp_path / 'r.json'}")


def test_unknown_truth_is_null_in_the_json_and_a_dash_in_the_table(tmp_path):
    import math

    from motor_twin.cli import _json_safe, format_table

    report = {"controller": "diarc", "metrics": {"e_max_m": 1e-6, "e_final_max_m": 1e-6, "e_rms_m": 1e-6,
                                                 "u_rms": 1.0, "c_u": 0.1},
              "parameters": {"names": ["mass"], "true": [math.nan], "final": [2.5], "error_pct": [math.nan]}}
    from motor_twin.cli import estimates_lines

    row = format_table([report]).splitlines()[2]
    assert row.split()[0] == "diarc" and row.split()[-1] == "-"          # error unknown: a dash
    assert estimates_lines([report]) == ["diarc final estimates: mass 2.5 kg"]
    assert _json_safe(report)["parameters"]["error_pct"] == [None]
    json.dumps(_json_safe(report), allow_nan=False)


@pytest.mark.parametrize("text, expect", [
    ("diarc,diarc", "--controllers: diarc is given twice"),
    ("diarc,lqr", "--controllers: 'lqr' is not a controller; choose from diarc, iarc, darc, pid"),
])
def test_controllers_list_mistakes_are_one_line(capsys, text, expect):
    assert main(["compare", "--controllers", text]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expect in err


@pytest.mark.parametrize("setting, expect", [
    ("motor.payload_change.mass=3.5", "motor.payload_change.at_s 1e+09 s is not before the session ends (0.1 s)"),
    ("motor.payload_change.at_s=0.05", "motor.payload_change.mass 2.75 kg equals motor.mass"),
])
def test_a_payload_change_that_changes_nothing_is_warned_about(capsys, setting, expect):
    assert main(["run", "--in-process", "--set", "duration_s=0.1", "--set", setting]) == 0
    assert expect in capsys.readouterr().err


def test_output_into_a_closed_pipe_is_no_traceback():
    import subprocess
    import sys

    from pathlib import Path

    session = Path(__file__).parent.parent / "configs" / "default.yaml"
    proc = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "check", str(session)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                    # like `| head -1` having read what it wanted
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipeError" not in err and "Exception ignored" not in err
    assert proc.returncode == 1


def test_version_and_a_hint_for_a_config_key_given_as_a_flag(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("motor-twin ")
    assert main(["run", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err == "motor-twin: error: unrecognized arguments: --duration (a config key? use --set duration_s=...)\n"


def test_a_broken_pipe_that_is_not_stdout_is_not_hidden(monkeypatch):
    import motor_twin.cli as cli

    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")    # e.g. a remote bus's socket

    monkeypatch.setitem(cli.COMMANDS, "check", broken)
    with pytest.raises(BrokenPipeError):
        main(["check", "whatever.yaml"])             # stdout here is pytest's capture, not a pipe


def test_the_results_table_fits_100_columns_with_file_labels():
    from motor_twin.cli import format_table

    def report(kind, e):
        params = None if kind == "pid" else {"names": ["mass", "viscous", "coulomb", "offset"],
                                             "true": [2.75, 11.25, 6.25, 5.0], "final": [2.75] * 4,
                                             "error_pct": [112.99, 33.94, 0.01, 100.0]}
        return {"controller": kind, "metrics": {"e_max_m": e, "e_final_max_m": e, "e_rms_m": e, "u_rms": 123.4,
                                                "c_u": 0.1}, "parameters": params}
    reports = [report(k, 1234e-6) for k in ("diarc", "iarc", "darc", "pid")]
    labels = [f"stiction_sweep:{r['controller']}" for r in reports]
    lines = format_table(reports, labels).splitlines()
    assert max(map(len, lines)) <= 100, "\n".join(lines)
    assert all(label in text for label, text in zip(labels, lines[2:]))


def test_seven_parameters_get_their_own_table_and_a_voltage_command_its_unit():
    """The electrical motor: u_rms in V, and the parameter errors below the metrics (beside
    them the rows were 115 columns)."""
    from motor_twin.cli import format_table

    names = ["mass", "viscous", "coulomb", "offset", "inductance", "resistance", "back_emf"]
    reports = [{"controller": k, "command": "voltage_V",
                "metrics": {"e_max_m": 15e-6, "e_final_max_m": 1.3e-6, "e_rms_m": 0.6e-6, "u_rms": 33.2, "c_u": 0.006},
                "parameters": {"names": names, "error_pct": [22.25] * 7}} for k in ("diarc", "iarc", "darc")]
    lines = format_table(reports).splitlines()
    assert max(map(len, lines)) <= 100, "\n".join(lines)
    assert "u_rms V" in lines[0] and "mass" not in lines[0]
    assert "" in lines and "back_emf %" in lines[lines.index("") + 1]
    rigid = format_table([{**reports[0], "command": "force_N", "parameters": {"names": names[:4], "error_pct": [1] * 4}}])
    assert "u_rms N" in rigid.splitlines()[0] and "mass %" in rigid.splitlines()[0]
