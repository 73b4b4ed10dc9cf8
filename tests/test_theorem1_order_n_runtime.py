"""Theorem 1 at n = 3 on a run: V with z1, z2 and z3 (z3 recorded by the derived controller)
against the a priori bound (29), and a payload change's jump in V carried by the bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motor_twin.config import load_session
from motor_twin.control.robust import order_n_check_constants, order_n_theorem1
from motor_twin.control.theorem1_order_n_step import (
    A_MARGIN, A_TRIP, NA, Z3_CHANNEL, order_n_check, order_n_check_start)
from motor_twin.control.trajectory import default_trajectory
from motor_twin.runtime.session import run_session
from test_theorem1_order_n import CONFIG, NARROW, SHORT

PAYLOAD = ["motor.payload_change={at_s: 0.25, mass: 2.85}"]


def _check_without_z3(session, rec):
    """The check as it was possible before z3 was recorded: V's z1, z2 part only."""
    th1 = order_n_theorem1(session, default_trajectory(session), True)
    k = order_n_check_constants(th1)
    acc = [0.0] * NA
    order_n_check_start(acc, k)
    for t, z1, z2 in zip(*(np.asarray(rec.view(n)).tolist() for n in ("t_s", "z1_m", "z2_m_s"))):
        order_n_check(acc, k, t, z1, z2, 0.0, t)
    return acc[A_TRIP], acc[A_MARGIN]


def test_a_payload_change_enlarges_the_n3_bound_and_the_report_says_why():
    s0 = load_session(CONFIG, NARROW + SHORT)
    s1 = load_session(CONFIG, NARROW + SHORT + PAYLOAD)
    before = order_n_theorem1(s0, default_trajectory(s0), True)
    after = order_n_theorem1(s1, default_trajectory(s1), True)
    assert before.lambda_v > 0 and math.isfinite(before.z1_bound_m)
    # V weighted by the true mass jumps at the change by up to M_max / M_min of the box
    assert after.jump == pytest.approx(2.9 / 2.6, rel=1e-12) and before.jump == 1.0
    assert after.z1_bound_m >= math.sqrt(after.jump) * before.z1_bound_m * (1 - 1e-12)
    assert any("payload change at 0.25 s" in note and "jump" in note for note in after.notes)
    rob = run_session(s1, "diarc").report["robust"]
    assert rob["payload_jump"] == pytest.approx(2.9 / 2.6, rel=1e-12)
    assert any("payload change at 0.25 s" in note for note in rob["notes"])


def test_the_run_time_check_at_n3_is_reported_and_counts_z3():
    """With (28) holding over the box, the report's run-time check has a margin, and it is the
    check of V with z3: at the start z3's part is most of V, so the margin is far smaller than
    V's z1, z2 part alone would give."""
    s = load_session(CONFIG, NARROW + SHORT)
    res = run_session(s, "diarc")
    rob = res.report["robust"]
    run_time = rob["theorem1"]["run_time"]
    assert Z3_CHANNEL in res.recorder.channels
    assert rob["z3_max"] == pytest.approx(float(np.max(np.abs(res.recorder.view(Z3_CHANNEL)))))
    assert run_time["within_bound"] is True and run_time["tripped_at_s"] is None
    _, partial_margin = _check_without_z3(s, res.recorder)
    assert 0.0 < run_time["margin"] < 0.5 * partial_margin


def test_a_force_step_above_delta_trips_the_n3_check_on_z3_first():
    """A 170 N step against the design's delta_N = 3 N: the current error z3 leaves the region
    the bound was taken over a few samples before z2 does, so the check with z3 trips earlier
    (and by a wider margin) than one on z1, z2 alone would."""
    s = load_session(CONFIG, NARROW + SHORT + ["motor.disturbances=[{kind: step, at_s: 0.2, value: 170}]"])
    res = run_session(s, "diarc")
    rob = res.report["robust"]
    run_time = rob["theorem1"]["run_time"]
    assert rob["theorem1"]["covered"] is False                      # the step exceeds delta_N
    assert run_time["within_bound"] is False
    partial_trip, partial_margin = _check_without_z3(s, res.recorder)
    assert 0.2 < run_time["tripped_at_s"] < partial_trip
    assert run_time["margin"] < partial_margin < 0.0
    rec = res.recorder
    row = int(np.flatnonzero(np.asarray(rec.view("t_s")) == run_time["tripped_at_s"])[0])
    assert abs(rec.view(Z3_CHANNEL)[row]) > rob["region_z"][2]       # z3's part tripped it
    assert abs(rec.view("z2_m_s")[row]) <= rob["region_z"][1]
