"""Theorem 1 as the design states it: a bound on what the designer assumed, that data can leave.

The run-time bound (control/robust.py) is built from the box Omega and the design's delta
(``controller.delta_N``); a plant whose disturbance exceeds delta must be able to leave it
while (28) holds, and the report must say when and by how much.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motor_twin.batch.engine import run_many
from motor_twin.config import load_session
from motor_twin.runtime.session import run_session

# A design that assumed a tight box and |Delta| <= 20 N; the plant gets a 200 N step at 1 s.
TIGHT = ["duration_s=1.6", "controller.delta_N=20", "controller.dc_max=20",
         "controller.bounds={mass: [2.5, 3.0], viscous: [10, 12.5], coulomb: [5, 7.5], offset: [-10, 20]}",
         "controller.initial={mass: 2.75, viscous: 11, coulomb: 6, offset: 0}"]
STEP = ["motor.disturbances=[{kind: step, at_s: 1.0, value: 200}]"]


def test_a_disturbance_beyond_delta_trips_the_run_time_check_where_it_starts():
    s = load_session(None, TIGHT + STEP)
    rob = run_session(s, "diarc").report["robust"]
    th1 = rob["theorem1"]
    assert rob["a_priori"]["lambda_v_1_s"] > 0                   # (28) holds for these gains
    assert th1["covered"] is False and "delta" in th1["not_covered_because"]
    trip = th1["run_time"]["tripped_at_s"]
    assert trip is not None and 1.0 <= trip <= 1.05, trip       # the first sample after the step
    assert th1["run_time"]["margin"] < 0 and th1["run_time"]["within_bound"] is False
    assert rob["within_bound"] is False and rob["z1_max_m"] > rob["z1_bound_m"]
    # the batch kernel finds the same sample and margin
    (row,) = run_many([(s, "diarc")])
    assert row["engine"] == "batch" and row["t1_covered"] is False
    assert row["t1_tripped_at_s"] == pytest.approx(trip, abs=1e-9)
    assert row["t1_margin"] == pytest.approx(th1["run_time"]["margin"], rel=1e-6)


def test_the_same_design_without_the_step_holds_with_margin():
    s = load_session(None, TIGHT)
    th1 = run_session(s, "diarc").report["robust"]["theorem1"]
    assert th1["covered"] is True and th1["not_covered_because"] is None
    assert th1["run_time"]["tripped_at_s"] is None and th1["run_time"]["margin"] > 0
    (row,) = run_many([(s, "diarc")])
    assert row["t1_within_bound"] is True and math.isnan(row["t1_tripped_at_s"])


def test_delta_defaults_to_what_the_session_disturbances_imply():
    """Without controller.delta_N the design assumes the session's own disturbances: the step
    is then inside delta and the session is covered."""
    s = load_session(None, ["duration_s=1.6"] + STEP)
    th1 = run_session(s, "diarc").report["robust"]["theorem1"]
    assert th1["delta_N"] == pytest.approx(200.0)
    assert th1["covered"] is True and th1["run_time"]["tripped_at_s"] is None


def test_the_run_time_bound_dominates_the_fastest_rise_the_box_allows():
    """The mass is only known to lie in [M_min, M_max]: with (22) met with equality, the
    lightest motor's z2 rises at 2 k2 / M_min towards eps_c / k2. The bound's decay rate is
    2 k2 / M_max, so without the factor M_max / M_min on eps_c / k2 that error would be
    outside it; with the factor it is inside at every instant."""
    from motor_twin.control.robust import _run_time_bounds

    m_min, m_max, k1, k2, eps_c = 1.25, 4.25, 300.0, 1000.0, 20.0
    t = np.linspace(1e-5, 0.05, 2000)
    c = eps_c / k2
    fastest = np.sqrt(c * (1.0 - np.exp(-2.0 * k2 / m_min * t)))
    z2_bound, _ = _run_time_bounds(t, m_max / m_min * c, 2.0 * k2 / m_max, k1, 0.0, 0.0)
    assert np.all(fastest <= z2_bound)
    without, _ = _run_time_bounds(t, c, 2.0 * k2 / m_max, k1, 0.0, 0.0)
    assert np.any(fastest > without)


def test_delta_n_is_checked_like_every_key():
    from motor_twin.config import ConfigError

    with pytest.raises(ConfigError, match="controller.delta_N"):
        load_session(None, ["controller.delta_N=-1"])
