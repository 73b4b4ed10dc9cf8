"""The derived design's step functions (control/general/step.py): what each does, and the same
floats compiled by numba on arrays as run plain on the scalar controller's lists."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from motor_twin.config import load_session
from motor_twin.control.general.build import build_general
from motor_twin.control.general.step import (
    direct_gain, fast_terms_step, least_squares_frozen, least_squares_resetting, row_filter_step)
from motor_twin.control.trajectory import default_trajectory

CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "electrical.yaml")


def _values(rng, count):
    return [rng.uniform(-1.0, 1.0) * 10.0 ** rng.uniform(-4.0, 2.0) for _ in range(count)]


def test_fast_terms_follow_eq_21_and_stay_inside_their_bounds():
    dc = [0.0, 0.5, -0.5]
    out = [9.0, 1e3, 2.0, -3.0]                 # u, z_1, z_2, z_3
    fast_terms_step(dc, out, [0.0, 10.0, 1e4], [1.0, 2.0, 4.0], 1e-3, 3)
    assert dc[0] == 0.0                          # gamma_d1 = 0: never adapted, however large z_1
    assert dc[1] == 0.5 + 1e-3 * 10.0 * 2.0
    assert dc[2] == -4.0                         # -0.5 - 30 held at -d_c3M


def test_direct_gain_is_minus_gamma_times_the_rows_weighted_by_z():
    n, p = 3, 7
    rng = np.random.default_rng(5)
    out = rng.normal(size=1 + n + n * p)
    out[2] = 0.0                                # a channel with z_i = 0 adds nothing
    g = rng.normal(size=(p, p))
    tau, zeta = np.zeros(p), np.zeros(p)
    direct_gain(out, n, p, g, tau, zeta)
    w = out[1 + n:].reshape(n, p)
    expected = -g @ (w.T @ out[1:1 + n])
    assert np.allclose(zeta, expected, rtol=1e-12, atol=1e-12)


def test_the_row_filters_start_at_rest_then_follow_two_first_order_sections():
    raw, s1, s2 = [2.0, -4.0], [0.0, 0.0], [0.0, 0.0]
    assert row_filter_step(raw, s1, s2, True, 0.25) == 4.0
    assert s1 == s2 == [2.0, -4.0]
    speed = row_filter_step([6.0, 0.0], s1, s2, False, 0.25)
    assert s1 == [3.0, -3.0] and s2 == [2.25, -3.75] and speed == 3.75


def test_least_squares_holds_gamma_at_its_bound_or_rate_limit_and_resets_it_to_rho0():
    assert least_squares_frozen(10.0, 1.01, 10.0, False)          # 10.1 > rho_max
    assert not least_squares_frozen(9.0, 1.01, 10.0, False)
    assert least_squares_frozen(1.0, 1.0, 10.0, True)             # the rate limit holds it too
    g = [[0.5, 0.1], [0.1, 0.5]]
    trace_inv, reset = least_squares_resetting(g, 3.0, 2.0, 0.5, 1.0, 4.0, 0.1)
    assert (trace_inv, reset) == (4.0, False) and g == [[0.5, 0.1], [0.1, 0.5]]
    trace_inv, reset = least_squares_resetting(g, 9.0, 2.0, 0.5, 1.0, 4.0, 0.1)   # 1 / 10 reaches rho1
    assert (trace_inv, reset) == (2.0 / 4.0, True) and g == [[4.0, 0.0], [0.0, 4.0]]


@pytest.mark.parametrize("name", ["fast_terms_step", "row_filter_step", "direct_gain", "least_squares_resetting"])
def test_each_step_gives_the_same_floats_compiled_on_arrays_and_plain_on_lists(name):
    rng = random.Random(11)
    n, p = 3, 7
    fn = {"fast_terms_step": fast_terms_step, "row_filter_step": row_filter_step, "direct_gain": direct_gain,
          "least_squares_resetting": least_squares_resetting}[name]
    fast = njit(fn)
    for _ in range(300):
        if name == "fast_terms_step":
            dc, out = _values(rng, n), _values(rng, 1 + n)
            gd, dm = [0.0] + [abs(v) for v in _values(rng, 2)], [abs(v) for v in _values(rng, n)]
            dt = 10.0 ** rng.uniform(-5.0, -2.0)
            arr = np.array(dc)
            fn(dc, out, gd, dm, dt, n)
            fast(arr, np.array(out), np.array(gd), np.array(dm), dt, n)
            assert dc == arr.tolist()
        elif name == "row_filter_step":
            raw, s1, s2 = _values(rng, 9), _values(rng, 9), _values(rng, 9)
            first = rng.random() < 0.1
            c = rng.uniform(0.0, 1.0)
            a1, a2 = np.array(s1), np.array(s2)
            assert fn(raw, s1, s2, first, c) == fast(np.array(raw), a1, a2, first, c)
            assert (s1, s2) == (a1.tolist(), a2.tolist())
        elif name == "least_squares_resetting":
            g = [_values(rng, p) for _ in range(p)]
            args = (abs(_values(rng, 1)[0]), abs(_values(rng, 1)[0]), 10.0 ** rng.uniform(-5.0, -2.0),
                    1.0 + 10.0 ** rng.uniform(-6.0, -2.0), 1e3, rng.choice([1e-3, 1e2]))
            ag = np.array(g)
            assert fn(g, *args) == fast(ag, *args)
            assert g == ag.tolist()
        else:
            out = _values(rng, 1 + n + n * p)
            g = [_values(rng, p) for _ in range(p)]
            tau, zeta = [0.0] * p, [0.0] * p
            at, az = np.zeros(p), np.zeros(p)
            fn(out, n, p, g, tau, zeta)
            fast(np.array(out), n, p, np.array(g), at, az)
            assert zeta == az.tolist()


@pytest.mark.parametrize("kind", ["diarc", "darc"])
def test_the_scalar_derived_controller_steps_through_them(kind, monkeypatch):
    """A derived controller's fast terms and DARC gain are these functions (patched to count)."""
    import motor_twin.control.general.controller as controller
    import motor_twin.control.general.estimator as estimator

    calls = []

    def counted(fn):
        def wrapper(*args):
            calls.append(fn.__name__)
            return fn(*args)
        return wrapper

    monkeypatch.setattr(controller, "fast_terms_step", counted(fast_terms_step))
    monkeypatch.setattr(controller, "direct_gain", counted(direct_gain))
    monkeypatch.setattr(estimator, "row_filter_step", counted(row_filter_step))
    s = load_session(CONFIG, ["duration_s=0.01"])
    ctrl = build_general(s, default_trajectory(s), kind)
    for k in range(5):
        ctrl.step(k * s.period_s, 0.0, 0.0)
    if kind == "diarc":
        assert calls.count("fast_terms_step") == 5 and calls.count("row_filter_step") == 3
    else:
        assert calls == ["direct_gain"] * 5
