"""The linear motor with electrical dynamics (n = 3) under the general DIARC design."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.direct import DirectDrive
from motor_twin.cli import main
from motor_twin.config import load_session
from motor_twin.control.general.build import build_general, compiled_design, gains, parameter_names
from motor_twin.control.general.estimator import GeneralRegressor
from motor_twin.control.robust import order_n_theorem1, theorem1
from motor_twin.control.projection import adapt_step
from motor_twin.runtime.drives import build_plant
from motor_twin.control.trajectory import default_trajectory
from motor_twin.runtime.session import run_session

CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "electrical.yaml")


@pytest.fixture(scope="module")
def diarc_run():
    return run_session(load_session(CONFIG), "diarc")


def test_n3_closed_loop_tracks(diarc_run):
    m = diarc_run.report["metrics"]
    assert m["e_final_max_m"] < 3e-6, m           # a few encoder counts on the last cycle
    assert m["e_max_m"] < 50e-6, m
    assert m["c_u"] < 0.05, m                     # no chattering voltage


def test_n3_estimates_of_physical_parameters_converge(diarc_run):
    p = diarc_run.report["parameters"]
    theta0 = load_session(CONFIG).controller.initial
    names = p["names"]
    assert names[-3:] == ["inductance", "resistance", "back_emf"]
    for name, true, err in zip(names, p["true"], p["error_pct"]):
        start = abs(getattr(theta0, name) - true) / (abs(true) or 1.0) * 100
        if name != "offset":
            assert start > 10.0, f"{name} started close to the truth: the test would prove nothing"
        # 0.2 %: what the Hermite quadrature of the current achieves (worst 0.07 %, Coulomb);
        # with the current's samples alone (trapezoids) inductance ended 1.0 % off, mass 0.5 %.
        assert err < 0.2, f"{name}: final error {err:.3f} %"


def test_n3_regressor_rows_are_exact_for_the_twin_data():
    """Batch LS of the filtered rows, fed the true theta for the quadrature, on noise-free
    sensors: any bias left is the discrete relation's, not the estimator's or the sensors'."""
    s = load_session(CONFIG, ["motor.current_resolution=0", "encoder.resolution=1e-9"])
    ctrl = build_general(s, default_trajectory(s), "diarc")
    reg = GeneralRegressor(ctrl.compiled, s.period_s, s.controller.estimator.filter_hz)
    drive = DirectDrive(build_plant(s), s.period_s)
    truth = list(s.motor.true_parameters) + list(s.motor.true_electrical)
    rows, ys = [[], []], [[], []]
    for k in range(6000):
        t = k * s.period_s
        x, f = drive.read(t)
        applied_V = ctrl._u_hist[1]             # the voltage held over [t_{k-1}, t_k)
        drive.write(ctrl.step(t, x, f))
        reg.update([x, None, f / s.motor.force_constant], applied_V, t - s.period_s, truth)
        if reg.ready and reg.speed > s.controller.estimator.min_speed:
            for r in range(2):
                rows[r].append(list(reg.F[r]))        # F is updated in place
                ys[r].append(reg.y[r])
    names = parameter_names(s)
    errors = {}
    for r, sup in enumerate(reg.supports):
        fit = np.linalg.lstsq(np.array(rows[r])[:, sup], np.array(ys[r]), rcond=None)[0]
        for j, v in zip(sup, fit):
            errors[names[j]] = abs(v - truth[j]) / abs(truth[j]) * 100
    # Trapezoids on the current gave mass 0.48 %, inductance 2.9 %, resistance 0.42 %.
    for name in ("mass", "inductance", "resistance", "back_emf", "offset"):
        assert errors[name] < 0.01, errors
    # Sf of the mean velocity is the mean of Sf only to second order (0.05 %, 0.09 %).
    assert errors["viscous"] < 0.15 and errors["coulomb"] < 0.15, errors


def test_n3_estimates_keep_lemma1_bounds_and_rate(diarc_run):
    rec = diarc_run.recorder
    s = load_session(CONFIG)
    lo, hi = s.controller.bounds.as_lists(parameter_names(s))
    th = rec.theta()
    assert (th >= np.array(lo) - 1e-12).all() and (th <= np.array(hi) + 1e-12).all()   # P1
    rate = np.linalg.norm(np.diff(th, axis=0), axis=1) / s.period_s
    assert rate.max() <= s.controller.estimator.rate_limit * (1 + 1e-9)               # P3


def _run_with_z(session, cycles):
    ctrl = build_general(session, default_trajectory(session), "diarc")
    plant = build_plant(session)
    drive = DirectDrive(plant, session.period_s)
    zs = []
    for k in range(cycles):
        t = k * session.period_s
        x, f = drive.read(t)
        drive.write(ctrl.step(t, x, f))
        zs.append(list(ctrl.z))
    return zs


def test_n3_tracking_error_within_theorem1_bound_under_uncertain_nonlinearities():
    ripple_N, step_N = 2.5, 15.0
    s = load_session(CONFIG, [
        f"motor.ripple.amplitude={ripple_N}",
        f"motor.disturbances=[{{kind: step, at_s: 1.0, value: {step_N}}}]"])
    k, ks, gd, dm = gains(s)
    names = parameter_names(s)
    lo, hi = s.controller.bounds.as_lists(names)
    truth = list(s.motor.true_parameters) + list(s.motor.true_electrical)
    traj = default_trajectory(s)
    th1 = theorem1(compiled_design(s), truth, lo, hi, k, ks, gd, dm,
                   [0.0, ripple_N + step_N, 0.0], traj, traj.duration_s)
    assert th1.lambda_v > 0, "condition (28) fails for the configured gains"
    zs = _run_with_z(s, 8000)
    v0 = th1.V(zs[0])
    worst = max(th1.V(z) / th1.bound_V(i * s.period_s, v0) for i, z in enumerate(zs) if i > 2)
    assert worst <= 1.0
    z1_bound = math.sqrt(2.0 * th1.eps_v / th1.lambda_v / th1.weights[0])
    assert max(abs(z[0]) for z in zs) < z1_bound


def test_condition_28_fails_for_a_too_weak_current_loop():
    s = load_session(CONFIG, ["controller.k3=0.01"])
    k, ks, gd, dm = gains(s)
    names = parameter_names(s)
    lo, hi = s.controller.bounds.as_lists(names)
    truth = list(s.motor.true_parameters) + list(s.motor.true_electrical)
    traj = default_trajectory(s)
    assert theorem1(compiled_design(s), truth, lo, hi, k, ks, gd, dm, [0, 0, 0], traj, 1.0).lambda_v <= 0


def test_every_electrical_arc_report_carries_theorem1():
    # a current loop stiff enough for (28) over the whole box (with k3 = 2 it fails at L_max)
    s = load_session(CONFIG, ["trajectory.cycles=1", "controller.k3=5"])
    robust = {kind: run_session(s, kind).report["robust"] for kind in ("diarc", "iarc", "darc")}
    for kind, r in robust.items():
        assert r["lambda_v_1_s"] > 0 and r["within_bound"] and r["over_omega"], (kind, r)
        assert r["z1_max_m"] < r["bound_m"], (kind, r)
    # Only DIARC has the fast terms: over the same state region its h counts their bounds
    # d_ciM of (21) (and the dc_hat they put in the law), IARC's does not.
    traj = default_trajectory(s)
    region = [1e-5, 1e-3, 0.05]
    diarc, iarc = (order_n_theorem1(s, traj, fast, region=region).h for fast in (True, False))
    assert diarc[0] == iarc[0] == 0.0
    assert diarc[1] - iarc[1] >= s.controller.dc_max and diarc[2] - iarc[2] >= s.controller.dc3_max


def test_electrical_report_says_when_condition_28_fails():
    robust = run_session(load_session(CONFIG, ["controller.k3=0.01", "duration_s=0.05"]),
                         "diarc").report["robust"]
    assert robust["lambda_v_1_s"] <= 0 and not robust["within_bound"]


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 7).flatmap(lambda p: st.tuples(
    st.lists(st.floats(-1, 1), min_size=p, max_size=p),          # theta in [-1, 1]^p
    st.lists(st.floats(-1e4, 1e4), min_size=p, max_size=p),      # Gamma tau
    st.lists(st.floats(0.1, 10), min_size=p * p, max_size=p * p),
    st.floats(0.1, 100.0))))
def test_lemma1_P1_P3_for_the_vector_law(case):
    theta, zeta, a, rate = case
    p = len(theta)
    A = np.array(a).reshape(p, p)
    gamma = (A @ A.T + 0.1 * np.eye(p)).tolist()                 # any SPD Gamma
    lo, hi = [-1.0] * p, [1.0] * p
    th = list(theta)
    dt = 5e-4
    for _ in range(20):
        before = list(th)
        adapt_step(th, list(zeta), gamma, lo, hi, rate, dt)
        assert all(l <= v <= h for v, l, h in zip(th, lo, hi))                      # P1
        step = math.sqrt(sum((x - y) ** 2 for x, y in zip(th, before))) / dt
        assert step <= rate * (1 + 1e-9)                                           # P3


def test_compare_runs_on_the_electrical_motor(capsys):
    assert main(["compare", CONFIG, "--controllers", "diarc,iarc,darc",
                 "--set", "trajectory.cycles=1"]) == 0
    out = capsys.readouterr().out
    for kind in ("diarc", "iarc", "darc"):
        assert f"\n{kind} " in out
    assert "inductance" in out and "back_emf" in out


@pytest.mark.parametrize("argv, key", [
    (["compare", "--set", "motor.model=electrical", "--controllers", "pid"], "--controllers"),
    (["run", "--set", "motor.model=electrical", "--set", "motor.voltage_limit=10"], "motor.voltage_limit"),
    (["run", "--set", "motor.model=electrical", "--set", "controller.bounds.inductance=[0.005, 0.008]"],
     "controller.bounds.inductance"),
])
def test_bad_electrical_input_is_one_line_exit_2(argv, key, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]
