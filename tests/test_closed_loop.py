"""Closed loop on the twin: the paper's claims, Theorems 1 and 2, and what a user relies on."""

from pathlib import Path

import numpy as np
import pytest

from motor_twin.config import load_session
from motor_twin.runtime.session import run_session

DISTURBED = ["motor.ripple.amplitude=2.5", "motor.disturbances=[{kind: step, at_s: 4.3, value: 15}]"]


def _runs(overrides, kinds):
    s = load_session(None, overrides)
    return {k: run_session(s, k).report for k in kinds}


@pytest.fixture(scope="module")
def parametric():
    return _runs([], ("diarc", "iarc", "darc"))


@pytest.fixture(scope="module")
def disturbed():
    return _runs(DISTURBED, ("diarc", "iarc", "darc", "pid"))


def _physical_errors(report):
    p = report["parameters"]
    return {n: e for n, e in zip(p["names"], p["error_pct"]) if n in ("mass", "viscous", "coulomb")}


def test_parametric_only_indirect_estimates_within_2_percent(parametric):
    for kind in ("diarc", "iarc"):
        errors = _physical_errors(parametric[kind])
        assert max(errors.values()) < 2.0, (kind, errors)


def test_parametric_only_darc_estimates_visibly_worse(parametric):
    darc = max(_physical_errors(parametric["darc"]).values())
    diarc = max(_physical_errors(parametric["diarc"]).values())
    assert darc > 5.0 and darc > 10 * diarc


def test_parametric_only_diarc_tracks_best(parametric):
    e = {k: r["metrics"]["e_rms_m"] for k, r in parametric.items()}
    assert e["diarc"] < e["iarc"] and e["diarc"] < e["darc"], e


def test_disturbed_diarc_beats_iarc_and_darc(disturbed):
    m = {k: r["metrics"] for k, r in disturbed.items()}
    for other in ("iarc", "darc"):
        assert m["diarc"]["e_rms_m"] < m[other]["e_rms_m"], (other, m)
        assert m["diarc"]["e_final_max_m"] < m[other]["e_final_max_m"], (other, m)


def test_disturbed_all_adaptive_designs_far_below_pid(disturbed):
    pid = disturbed["pid"]["metrics"]["e_rms_m"]
    for kind in ("diarc", "iarc", "darc"):
        assert disturbed[kind]["metrics"]["e_rms_m"] < pid / 1.4, kind
    assert disturbed["diarc"]["metrics"]["e_rms_m"] < pid / 5


def test_theorem2_persistent_excitation_estimates_converge_and_error_decays():
    s = load_session(None, ["trajectory.kind=multisine", "duration_s=8",
                            "trajectory.amplitudes=[0.1, 0.03, 0.01]",
                            "trajectory.frequencies_hz=[0.5, 1.3, 2.9]"])
    r = run_session(s, "diarc")
    errors = r.report["parameters"]["error_pct"]
    assert max(errors) < 1.0, errors
    t, z1 = r.recorder.view("t_s"), r.recorder.view("z1_m")
    early = np.sqrt(np.mean(z1[t < 1.0] ** 2))
    late = np.sqrt(np.mean(z1[t > 6.0] ** 2))
    assert late < early / 2, (early, late)


def test_theorem1_bound_holds_with_bounded_disturbances():
    s = load_session(None, ["motor.ripple.amplitude=2.5",
                            "motor.disturbances=[{kind: sine, amplitude: 20, frequency_hz: 3}, "
                            "{kind: random, amplitude: 5, bandwidth_hz: 50}]"])
    for kind in ("diarc", "iarc", "darc"):
        robust = run_session(s, kind).report["robust"]
        assert robust["within_bound"], (kind, robust)
        assert robust["z1_max_m"] < robust["z1_bound_m"]


def test_payload_change_is_followed_by_the_mass_estimate():
    s = load_session(None, ["motor.payload_change={at_s: 4.0, mass: 3.75}", "trajectory.cycles=7"])
    r = run_session(s, "diarc")
    p = r.report["parameters"]
    assert p["true"][0] == 3.75
    assert p["error_pct"][0] < 2.0, p


def test_same_seed_reruns_are_bit_identical():
    s = load_session(None, DISTURBED + ["motor.disturbances=[{kind: random, amplitude: 3}]", "duration_s=1"])
    a, b = run_session(s).recorder, run_session(s).recorder
    for name in ("position_m", "force_cmd_N", "z1_m"):
        assert np.array_equal(a.view(name), b.view(name))
    assert np.array_equal(a.theta(), b.theta())


def test_force_command_respects_the_force_limit():
    s = load_session(None, ["motor.force_limit=20", "duration_s=1"])
    r = run_session(s, "diarc")
    assert np.max(np.abs(r.recorder.view("force_applied_N"))) <= 20.0
    assert np.max(np.abs(r.recorder.view("force_cmd_N"))) <= 20.0


@pytest.mark.parametrize("kind", ["sine", "multisine"])
def test_other_trajectories_track_within_micrometres(kind):
    s = load_session(None, [f"trajectory.kind={kind}", "duration_s=4"])
    r = run_session(s, "diarc").report
    assert r["metrics"]["e_rms_m"] < 5e-6, r["metrics"]


def test_gain_warning_flags_the_2khz_gains_at_1khz_and_the_1khz_session_tracks():
    from motor_twin.control.tuning import gain_warning

    assert gain_warning(load_session(None)) is None
    assert "rate_hz 1000" in gain_warning(load_session(None, ["rate_hz=1000"]))
    s = load_session(Path(__file__).parent.parent / "configs" / "1khz.yaml")
    assert gain_warning(s) is None
    reports = {k: run_session(s, k).report for k in ("diarc", "iarc", "darc")}
    assert reports["diarc"]["metrics"]["e_rms_m"] < 3e-6
    assert reports["diarc"]["metrics"]["e_rms_m"] < min(reports[k]["metrics"]["e_rms_m"] for k in ("iarc", "darc"))


def test_fast_term_absorbs_a_constant_disturbance_with_the_right_sign():
    """Eq. (21): with the estimator frozen at the truth, dc_hat settles at the disturbance."""
    s = load_session(None, ["controller.initial={mass: 2.75, viscous: 11.25, coulomb: 6.25, offset: 5}",
                            "controller.estimator.min_speed=100", "duration_s=3",
                            "motor.disturbances=[{kind: constant, value: 12}]"])
    r = run_session(s, "diarc")
    dc = r.recorder.view("dc_hat_N")
    assert abs(dc[-200:].mean() - 12.0) < 1.0           # u contains -dc_hat: +12 N pushes dc_hat to +12
    assert np.max(np.abs(dc)) <= s.controller.dc_max    # projection bound of (21)
    assert r.report["metrics"]["e_rms_m"] < 2e-6
