"""Config: defaults, overrides, and one clear line for every kind of bad input."""

import subprocess
import sys

import pytest

from motor_twin.config import ConfigError, load_session


def test_defaults_match_the_engineering_notes(default_session):
    s = default_session
    assert s.rate_hz == 2000 and s.encoder.resolution == 1e-6
    assert s.motor.true_parameters == (2.75, 11.25, 6.25, 5.0)
    assert s.motor.force_limit == 500 and s.controller.kind == "diarc"


def test_set_overrides_use_dotted_names_and_yaml_values():
    s = load_session(None, ["motor.mass=3.5", "motor.disturbances=[{kind: step, at_s: 4.3, value: 15}]",
                            "trajectory.kind=sine"])
    assert s.motor.mass == 3.5
    assert s.motor.disturbances[0].kind == "step" and s.motor.disturbances[0].value == 15.0
    assert s.trajectory.kind == "sine"


@pytest.mark.parametrize("override, fragment", [
    ("motor.mass=-1", "motor.mass: -1 is out of range; allowed (0"),
    ("rate_hz=0", "rate_hz: 0 is out of range"),
    ("motor.masss=3", "motor.masss: unknown key; allowed here: model, mass"),
    ("motor.mass=heavy", "motor.mass: expected a number, got 'heavy'"),
    ("controller.kind=mpc", "controller.kind: 'mpc' is not allowed; choose one of diarc, iarc, darc, pid"),
    ("controller.bounds.mass=[2.5, 4.0]", "controller.initial.mass: 2 lies outside controller.bounds.mass [2.5, 4]"),
    ("controller.bounds.viscous=[1, 5]", "controller.bounds.viscous: [1, 5] does not contain the nominal motor.viscous 11.25"),
    ("controller.bounds.mass=[4, 3]", "controller.bounds.mass: expected [min, max] with min < max"),
    ("controller.estimator.gamma=[1, 1, 1, -1]", "controller.estimator.gamma: must be symmetric positive definite"),
    ("trajectory.kind=csv", "trajectory.file: required when trajectory.kind is csv"),
    ("motor.payload_change={at_s: 3, mass: 9}", "motor.payload_change.mass: 9 kg lies outside controller.bounds.mass"),
])
def test_bad_values_name_the_key_and_what_is_allowed(override, fragment):
    with pytest.raises(ConfigError) as err:
        load_session(None, [override])
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_malformed_yaml_names_the_line(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("rate_hz: 2000\nmotor:\n  mass: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: malformed YAML at line \d+"):
        load_session(f)


def test_shipped_configs_are_valid():
    from pathlib import Path

    files = sorted(Path(__file__).parent.parent.glob("configs/*.yaml"))
    assert files, "configs/ ships no session files"
    for f in files:
        load_session(f)


def test_default_yaml_equals_built_in_defaults():
    from pathlib import Path

    assert load_session(Path(__file__).parent.parent / "configs" / "default.yaml") == load_session(None)


def test_cli_bad_input_exits_2_with_one_line_and_no_traceback(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("motor:\n  mass: 0\n")
    for argv in (["run", str(f)], ["run", "--set", "motor.nope=1"], ["compare", "--controllers", "diarc,mpc"],
                 ["check", str(tmp_path / "missing.yaml")], ["run", "--bogus"]):
        proc = subprocess.run([sys.executable, "-m", "motor_twin.cli", *argv], capture_output=True, text=True)
        assert proc.returncode == 2, (argv, proc.stderr)
        assert "Traceback" not in proc.stderr
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("motor-twin: error: "), (argv, proc.stderr)


@pytest.mark.parametrize("item, expect", [
    ("{kind: step, value: 15, frequency_hz: 3}", "motor.disturbances[0].frequency_hz: a step disturbance does not use it; its keys: value, at_s"),
    ("{amplitude: 2}", "motor.disturbances[0].amplitude: a constant disturbance does not use it; its keys: value"),
    ("{kind: [step], value: 1}", "motor.disturbances[0].kind: "),
])
def test_a_disturbance_key_its_kind_ignores_is_refused(item, expect):
    with pytest.raises(ConfigError) as err:
        load_session(None, [f"motor.disturbances=[{item}]"])
    assert str(err.value).startswith(expect) and "\n" not in str(err.value)
