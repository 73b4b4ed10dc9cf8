"""Outputs are opened only after every input was checked: a bad trajectory CSV or drive EDS
leaves an existing frame log, recording and report as they were."""

import pytest

from motor_twin.cli import main

BAD_INPUTS = {
    "csv not utf-8": (["trajectory.kind=csv", "trajectory.file=t.csv"], b"t_s,position_m\n0,0\n0.01,0\xff\n"),
    "csv one row": (["trajectory.kind=csv", "trajectory.file=t.csv"], b"t_s,position_m\n0,0\n"),
    "eds not an eds": (["drive.eds=t.csv"], b"this is not an EDS\n"),
}


@pytest.mark.parametrize("command", ["run", "compare"])
@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_a_bad_input_leaves_existing_outputs_untouched(tmp_path, capsys, monkeypatch, command, case):
    overrides, content = BAD_INPUTS[case]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "t.csv").write_bytes(content)
    old = {name: f"the {name} of yesterday's run\n".encode() for name in ("frames.log", "run.rrd", "report.json")}
    for name, data in old.items():
        (tmp_path / name).write_bytes(data)
    args = [command, "--report", "report.json", "--rerun", "save=run.rrd"]
    if command == "run":
        args += ["--frames", "frames.log"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("motor-twin: error: ")
    for name, data in old.items():
        assert (tmp_path / name).read_bytes() == data, name


def test_motor_twin_drive_reads_its_eds_before_it_opens_the_frame_log(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.eds").write_text("this is not an EDS\n")
    (tmp_path / "frames.log").write_text("yesterday\n")
    assert main(["drive", "--frames", "frames.log", "--set", "drive.eds=bad.eds", "--set", "bus.interface=remote",
                 "--set", "bus.channel=ws://127.0.0.1:1/", "--duration", "0.1"]) == 2
    assert capsys.readouterr().err.strip().startswith("motor-twin: error: drive.eds")
    assert (tmp_path / "frames.log").read_text() == "yesterday\n"
