"""Trajectories: limits kept, derivatives consistent to order 3, CSV input checked."""

import numpy as np
import pytest

from motor_twin.control.trajectory import Sinusoid, TrajectoryError, from_csv, point_to_point


def _sample(traj, t):
    return np.array([traj.at(float(tk)) for tk in t])


def _check_derivatives(traj, t_end, dt=1e-5):
    t = np.arange(0.0, t_end, dt)
    y = _sample(traj, t)
    for order in range(3):     # d/dt of column i equals column i+1 (trapezoid integral test)
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:, order + 1] + y[:-1, order + 1]) * dt)])
        # the trapezoid rule is exact to O(dt) across the jerk steps of a piecewise profile
        tol = 1e-6 * (1 + np.max(np.abs(y[:, order]))) + 10 * dt * np.max(np.abs(y[:, order + 1]))
        assert np.max(np.abs(y[:, order] - y[0, order] - integral)) < tol, order


def test_point_to_point_respects_limits_and_returns_home():
    traj = point_to_point(0.4, 1.0, 12.0, 1200.0, 0.4, 2)
    t = np.arange(0.0, traj.duration_s + 0.1, 1e-4)
    y = _sample(traj, t)
    assert np.max(y[:, 0]) == pytest.approx(0.4, abs=1e-12)
    assert np.max(np.abs(y[:, 1])) <= 1.0 + 1e-9
    assert np.max(np.abs(y[:, 2])) <= 12.0 + 1e-9
    assert np.max(np.abs(y[:, 3])) <= 1200.0 + 1e-9
    assert abs(y[-1, 0]) < 1e-12 and abs(y[-1, 1]) < 1e-12
    # the dwell holds still
    at_top = y[(y[:, 0] > 0.4 - 1e-12)]
    assert len(at_top) > 0.35 / 1e-4 and np.all(np.abs(at_top[:, 1]) < 1e-9)
    assert traj.last_cycle_start_s == pytest.approx(traj.duration_s / 2)
    assert traj.last_cycle_start(traj.duration_s) == traj.last_cycle_start_s
    assert traj.last_cycle_start(0.9 * traj.duration_s) == 0.0     # only the first cycle is complete


def test_short_move_lowers_the_peak_speed_but_still_arrives():
    traj = point_to_point(0.01, 1.0, 12.0, 1200.0, 0.1, 1)
    y = _sample(traj, np.arange(0.0, traj.duration_s, 1e-4))
    assert np.max(y[:, 0]) == pytest.approx(0.01, abs=1e-12)
    assert np.max(np.abs(y[:, 1])) < 1.0


@pytest.mark.parametrize("traj, t_end", [
    (point_to_point(0.4, 1.0, 12.0, 1200.0, 0.2, 1), 1.6),
    (Sinusoid([0.1], [1.0], 3.0), 2.5),
    (Sinusoid([0.1, 0.03], [0.5, 2.9], 5.0), 3.0),
])
def test_derivatives_are_consistent_to_order_three(traj, t_end):
    _check_derivatives(traj, t_end)


def test_sine_starts_at_rest_and_is_a_pure_sine_after_the_fade_in():
    traj = Sinusoid([0.1], [1.0], 5.0)
    assert traj.at(0.0) == (0.0, 0.0, 0.0, 0.0)
    x, v, a, j = traj.at(2.25)
    assert x == pytest.approx(0.1) and v == pytest.approx(0.0, abs=1e-12)


def test_csv_trajectory_roundtrip(tmp_path):
    t = np.arange(0.0, 2.0001, 0.01)
    x = 0.05 * (1 - np.cos(np.pi * t))
    f = tmp_path / "traj.csv"
    f.write_text("t_s,position_m\n" + "\n".join(f"{a:.4f},{b:.9f}" for a, b in zip(t, x)))
    traj = from_csv(str(f))
    assert traj.duration_s == pytest.approx(2.0)
    assert traj.at(0.5)[0] == pytest.approx(0.05, abs=1e-6)
    assert traj.at(0.5)[1] == pytest.approx(0.05 * np.pi, rel=1e-3)
    _check_derivatives(traj, 2.0)


@pytest.mark.parametrize("body, message", [
    ("0,0\n0.01,0\n0.02,0\n0.05,0\n0.06,0\n", "gap of 0.03 s before t = 0.05 s"),
    ("0,0\n0.01,0\n0.01,0\n0.02,0\n", "time 0.01 s does not increase"),
    ("0,0\n0.01,zero\n", ":2: expected two numbers"),
    ("0,0\n0.01,0\n", "need at least 4 samples"),
])
def test_bad_csv_is_refused_with_file_and_line(tmp_path, body, message):
    f = tmp_path / "bad.csv"
    f.write_text(body)
    with pytest.raises(TrajectoryError, match=message):
        from_csv(str(f))
