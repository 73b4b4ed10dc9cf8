"""The a priori bound over Omega takes the desired trajectory over time segments: every instant's
position, velocity, acceleration and jerk must lie in the ranges of a segment that holds it,
just before and just after the jerk's switch instants included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motor_twin.control.general import trajectory_enclosure as te
from motor_twin.control.trajectory import Sinusoid, point_to_point

ORDER = 3
CONFIGS = Path(__file__).parent.parent / "configs"
SAMPLE_S = 1e-3


def _dense_times(trajectory, end_s, per_sample=17):
    """A fine grid, and each break of a piecewise trajectory a hair before and after."""
    ts = list(np.linspace(0.0, end_s, int(end_s / SAMPLE_S) * per_sample + 1))
    for b in getattr(trajectory, "breaks", []):
        for d in (-1e-9, -1e-7, 0.0, 1e-9, 1e-7):
            if 0.0 <= b + d <= end_s:
                ts.append(b + d)
    return np.array(sorted(ts))


def _outside(enc, trajectory, ts):
    """The instants whose values lie in no segment that holds them (empty: enclosed)."""
    missed = []
    for t in ts:
        y = np.array(trajectory.at(float(t))[: ORDER + 1])
        holds = (enc.t_lo <= t) & (t <= enc.t_hi)
        inside = holds & np.all((enc.lo <= y) & (y <= enc.hi), axis=1)
        if not inside.any():
            missed.append((float(t), y))
    return missed


# a move whose jerk pulses (a_max / j_max = 0.12 ms) are shorter than a sample
SHORT_PULSES = dict(distance=0.01, v_max=0.5, a_max=12.0, j_max=1e5, dwell_s=0.01, cycles=1)
DEFAULT_MOVE = dict(distance=0.4, v_max=1.0, a_max=12.0, j_max=1200.0, dwell_s=0.4, cycles=1)


@pytest.mark.parametrize("move", [DEFAULT_MOVE, SHORT_PULSES], ids=["default", "short_pulses"])
def test_every_instant_of_a_point_to_point_move_is_inside_the_enclosure(move):
    tr = point_to_point(**move)
    end = tr.duration_s + 0.05                      # the hold after the end too
    enc = te.trajectory_enclosure(tr, ORDER, SAMPLE_S, end)
    assert enc.proven
    assert _outside(enc, tr, _dense_times(tr, end)) == []
    # no segment straddles a switch of the jerk
    for a, b in zip(enc.t_lo, enc.t_hi):
        assert not any(a < br < b for br in tr.breaks)


def test_the_sampled_margin_misses_jerk_pulses_shorter_than_a_sample():
    """The margin the bound used before (each derivative over 5 samples, widened by its
    largest step between neighbours) does not see a jerk pulse that falls between samples:
    the exact ranges on the pieces do."""
    tr = point_to_point(**SHORT_PULSES)
    ts = _dense_times(tr, tr.duration_s)
    missed = _outside(te._sampled(tr, ORDER, SAMPLE_S, tr.duration_s), tr, ts)
    assert missed, "the sampled margin happened to cover every instant"
    assert any(abs(y[3]) == pytest.approx(tr.coeffs[0][3] * 6.0) for _, y in missed)   # the jerk
    assert _outside(te.trajectory_enclosure(tr, ORDER, SAMPLE_S), tr, ts) == []


def test_a_faded_sine_is_inside_its_enclosure_with_a_proven_slope():
    tr = Sinusoid([0.1, 0.03], [1.0, 2.9], 2.5)
    enc = te.trajectory_enclosure(tr, ORDER, SAMPLE_S)
    assert enc.proven
    assert _outside(enc, tr, _dense_times(tr, tr.duration_s, per_sample=7)) == []
    # the slope bounds are at least the largest next derivative seen on the grid
    ts = np.linspace(0.0, tr.duration_s, 20001)
    ys = np.array([tr.at(float(t)) for t in ts])
    slopes = te._sinusoid_slopes(tr, ORDER)
    for k in range(ORDER):
        assert np.max(np.abs(ys[:, k + 1])) <= slopes[k]


@pytest.mark.parametrize("config", ["default", "sine"])
def test_the_rigid_bound_takes_h_over_every_instant_not_only_the_sampled_ones(config):
    """At n = 2 the regressor part of h, |x1d''| dM + |x1d'| dB + |Sf(x1d')| dAf + dd over the
    box's widths, is taken over the enclosure's segments: at least its sup over a grid 100x
    finer than the 1 ms the bound samples at (the sine's peaks fall between those samples)."""
    from motor_twin.config import load_session

    _assert_rigid_h_covers_every_instant(load_session(CONFIGS / f"{config}.yaml", []), 1e-5)


def _assert_rigid_h_covers_every_instant(s, step_s: float):
    """The rigid bound's regressor part of h is at least its value at every instant of a grid
    of ``step_s``, and the enclosure it used is proven (no note says "from samples")."""
    from motor_twin.control.apriori_rigid import rigid_apriori
    from motor_twin.control.trajectory import default_trajectory
    from motor_twin.plant.smooth_sign import smooth_sign

    tr = default_trajectory(s)
    lo, hi = s.controller.bounds.as_lists()
    w = [b - a for a, b in zip(lo, hi)]
    sf = smooth_sign(s.motor.friction_shape, s.motor.friction_velocity)
    dense = max(abs(f[2]) * w[0] + abs(f[1]) * w[1] + abs(sf(f[1])) * w[2] + w[3]
                for f in (tr.at(k * step_s) for k in range(int(tr.duration_s / step_s))))
    bound = rigid_apriori(s, tr, True)
    assert bound.h_desired >= dense
    assert not [n for n in bound.notes if "from samples" in n]      # enclosed, proven


def _path(**keys):
    """One XY path (control/path.py) from the path section's keys over its defaults."""
    from motor_twin.config.schema import XYPath
    from motor_twin.control.path import XYPathCurve

    return XYPathCurve(XYPath(**keys))


PATHS = {
    "circle": dict(kind="circle"),
    "line": dict(kind="line"),
    "figure_eight": dict(kind="figure_eight"),
    "fast_circle": dict(kind="circle", radius_m=0.01, center_m=(0.0, 0.01), speed_m_s=1.0, ramp_s=0.02,
                        revolutions=3.0),
}


@pytest.mark.parametrize("keys", list(PATHS.values()), ids=list(PATHS))
@pytest.mark.parametrize("axis", [0, 1], ids=["x", "y"])
def test_every_instant_of_an_xy_path_coordinate_is_inside_a_proven_enclosure(keys, axis):
    from motor_twin.control.path import PathCoordinate

    curve = _path(**keys)
    tr = PathCoordinate(curve, axis)
    end = tr.duration_s + 0.05                      # held after the end too
    enc = te.trajectory_enclosure(tr, ORDER, SAMPLE_S, end)
    assert enc.proven
    assert _outside(enc, tr, _dense_times(tr, end, per_sample=5)) == []
    # the slope bounds are at least the largest next derivative seen on the grid (x'''' by
    # differences of x''')
    from motor_twin.control.general.path_slopes import path_slopes

    ts = np.linspace(0.0, tr.duration_s, 40001)
    ys = np.array([tr.at(float(t)) for t in ts])
    slopes = path_slopes(curve, axis, ORDER)
    for k in range(ORDER):
        assert np.max(np.abs(ys[:, k + 1])) <= slopes[k]
    assert np.max(np.abs(np.diff(ys[:, 3]) / np.diff(ts))) <= slopes[3]


def test_a_halved_path_slope_lets_instants_out():
    """The widening is what holds the instants between samples: with half the proven L a
    line whose ramp lasts one sample has instants outside (its jerk peaks between samples)."""
    from motor_twin.control.path import PathCoordinate

    sample_s = 0.02
    tr = PathCoordinate(_path(kind="line", speed_m_s=0.2, ramp_s=sample_s), 0)
    ts = np.linspace(0.0, tr.duration_s, int(tr.duration_s / sample_s) * 40 + 1)
    assert _outside(te.trajectory_enclosure(tr, ORDER, sample_s), tr, ts) == []
    proven = te.path_slopes
    try:
        te.path_slopes = lambda *args: [0.5 * v for v in proven(*args)]
        missed = _outside(te.trajectory_enclosure(tr, ORDER, sample_s), tr, ts)
    finally:
        te.path_slopes = proven
    assert missed


def test_a_csv_path_is_enclosed_on_its_spline_pieces(tmp_path):
    from motor_twin.control.path import PathCoordinate

    file = tmp_path / "path.csv"
    ts = np.arange(0.0, 0.6001, 0.01)
    xs = 0.03 * np.sin(2.0 * np.pi * ts / 0.6) ** 2
    ys = 0.02 * np.sin(2.0 * np.pi * ts / 0.3) + 0.001 * np.sin(97.0 * ts)
    file.write_text("t_s,x_m,y_m\n" + "".join(f"{t:.6f},{x:.9f},{y:.9f}\n" for t, x, y in zip(ts, xs, ys)))
    curve = _path(kind="csv", file=str(file))
    for axis in (0, 1):
        tr = PathCoordinate(curve, axis)
        end = tr.duration_s + 0.05
        enc = te.trajectory_enclosure(tr, ORDER, SAMPLE_S, end)
        assert enc.proven
        dense = list(_dense_times(tr, end, per_sample=9))
        dense += [b + d for b in ts for d in (-1e-9, 0.0, 1e-9) if 0.0 <= b + d <= end]   # the knots
        assert _outside(enc, tr, np.array(dense)) == []


def test_the_rigid_bound_of_an_xy_stage_has_its_desired_trajectory_proven():
    """Both axes of configs/xy.yaml follow a circle: the bound's h is taken over every instant
    of each axis's coordinate, and no note says the trajectory was enclosed from samples."""
    from motor_twin.config import axis_sessions, load_session

    for s in axis_sessions(load_session(CONFIGS / "xy.yaml", [])):
        _assert_rigid_h_covers_every_instant(s, 1e-4)
