"""twin-config: the twin of the axis a recording came from."""

import pytest

from motor_twin.cli import main
from motor_twin.config import load_session

from bus_helpers import channel


def test_the_twin_of_an_axis_has_its_estimated_parameters_and_predicts_it(tmp_path, capsys):
    rrd, axis = tmp_path / "axis.rrd", tmp_path / "axis.yaml"
    # "the axis": a twin heavier and stickier than the default, run over the bus
    assert main(["run", "--set", f"bus.channel={channel()}", "--set", "motor.mass=3.5", "--set", "motor.coulomb=8",
                 "--set", "duration_s=4", "--rerun", f"save={rrd}"]) == 0
    assert main(["twin-config", str(rrd), "-o", str(axis)]) == 0
    out = capsys.readouterr().out
    assert f"written to {axis}" in out and f"motor-twin compare {axis}" in out
    s = load_session(axis)
    assert s.motor.mass == pytest.approx(3.5, rel=0.02) and s.motor.coulomb == pytest.approx(8.0, rel=0.02)
    lo, hi = s.controller.bounds.mass
    assert lo < s.motor.mass < hi and s.drive.kind == "twin"
    assert main(["compare", str(axis), "--controllers", "diarc,pid", "--set", "duration_s=2", "--set",
                 f"bus.channel={channel()}"]) == 0
    assert "diarc" in capsys.readouterr().out


def test_a_recording_without_estimates_is_one_line_exit_2(tmp_path, capsys):
    rrd = tmp_path / "pid.rrd"
    assert main(["run", "--controller", "pid", "--in-process", "--set", "duration_s=0.2", "--rerun", f"save={rrd}"]) == 0
    capsys.readouterr()
    assert main(["twin-config", str(rrd), "-o", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no estimates of mass, viscous, coulomb, offset" in err
    assert not (tmp_path / "x.yaml").exists()
