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


def test_h_counts_every_uncertain_term_even_where_the_axis_stands_still():
    """h bounds |w| whatever the signals: standing still (every regressor row but the offset's
    zero, no velocity error) it is still the offset's width, plus d_cM of the fast term
    (DIARC), plus delta. The run's h_max is at least that floor, in the report and the batch
    row alike, and a moving axis adds the inertia, viscous and friction rows on top."""
    s = load_session(None, TIGHT)
    lo, hi = s.controller.bounds.as_lists()
    floor = (hi[3] - lo[3]) + 20.0 + 20.0                       # offset width, dc_max, delta_N of TIGHT
    rob = run_session(s, "diarc").report["robust"]
    (row,) = run_many([(s, "diarc")])
    assert row["engine"] == "batch"
    for h_max in (rob["h_max_N"], row["t1_h_max_N"]):
        assert h_max > floor * (1 + 1e-6), (h_max, floor)
    # and IARC, without the fast term, by d_cM less at the same samples' signals
    iarc = run_session(s, "iarc").report["robust"]
    assert iarc["h_max_N"] > floor - 20.0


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
    from motor_twin.control.theorem1_step import NRUN, R_TRIP, run_time_check, run_time_start

    m_min, m_max, k1, k2, ks2, eps_c = 1.25, 4.25, 300.0, 1000.0, 1.0, 20.0
    h = math.sqrt(4.0 * ks2 * eps_c)                 # (22) with equality: h^2 / (4 ks2) = eps_c
    t = np.linspace(0.0, 0.05, 2000)
    fastest = np.sqrt(eps_c / k2 * (1.0 - np.exp(-2.0 * k2 / m_min * t)))

    def first_outside(ratio):
        acc = [0.0] * NRUN
        run_time_start(acc)
        for k, (tk, z2) in enumerate(zip(t.tolist(), fastest.tolist())):
            run_time_check(acc, tk, 0.0, z2, h, 2.0 * k2 / m_max, k1, ratio, 4.0 * ks2 * k2, k)
        return acc[R_TRIP]

    assert first_outside(m_max / m_min) == -1.0
    assert first_outside(1.0) > 0


def test_delta_n_is_checked_like_every_key():
    from motor_twin.config import ConfigError

    with pytest.raises(ConfigError, match="controller.delta_N"):
        load_session(None, ["controller.delta_N=-1"])


# ---- a priori: h over Omega and the state region the bound implies -------------------------

BOX = {"mass": (2.25, 3.25), "viscous": (5.0, 17.5), "coulomb": (2.5, 10.0), "offset": (-50.0, 50.0)}
CLOSING = ["controller.bounds.mass=[2.25, 3.25]", "controller.initial.mass=2.5"]


def _corners(box_overrides, box):
    import itertools

    names = list(box)
    for corner in itertools.product(*(box[n] for n in names)):
        yield box_overrides + [f"motor.{n}={v}" for n, v in zip(names, corner)]


# Full desired compensation leaves (k1 M - B) z1' in w (control/compensation.py): with the
# default gains its region does not close even on the narrow box (loop gain 1.7); a smaller
# k1 and a larger k_s2 close it (0.83) and keep the sampled loop well damped.
CLOSING_GAINS = {"desired": ["controller.k1=150", "controller.ks2=1000"], "desired_velocity": [], "state": []}


@pytest.mark.parametrize("compensation", ["desired", "desired_velocity", "state"])
def test_no_sample_of_a_campaign_at_the_corners_of_omega_leaves_the_a_priori_bound(compensation):
    """16 sessions with the true parameters at the corners of the box (and one whose payload
    jumps from the lightest to the heaviest mass), DIARC and IARC: every recorded sample is
    inside the a priori bound, and the bound is a priori (its state region closes)."""
    base = ["duration_s=1.6", f"controller.compensation={compensation}"] + CLOSING + CLOSING_GAINS[compensation]
    sessions = [load_session(None, base + ov) for ov in _corners([], BOX)]
    sessions.append(load_session(None, base + ["motor.mass=2.25", "motor.payload_change={at_s: 0.7, mass: 3.25}"]))
    items = [(s, k) for s in sessions for k in ("diarc", "iarc")]
    rows = run_many(items)
    for (s, k), row in zip(items, rows):
        assert row["engine"] == "batch" and row["t1_covered"] is True
        assert row["t1ap_region_closes"] is True
        assert row["t1ap_within_bound"] is True, (k, s.motor.true_parameters)
        assert row["t1_z1_max_m"] < row["t1ap_bound_m"] < 0.01
    # the scalar report of one corner says the same, with the region it took h over
    ap = run_session(sessions[0], "diarc").report["robust"]["a_priori"]
    assert ap["region_closes"] is True and ap["within_bound"] is True
    assert ap["dz1_max_m_s"] < ap["region_dz1_m_s"]
    assert ap["compensation"] == compensation


def test_the_default_box_does_not_close_and_says_over_which_region_its_bound_is():
    """With the default mass range (1.25-4.25 kg) h grows with the velocity error faster than
    the bound shrinks it (k1 times the mass range against the gains): no region closes, and
    the report gives the bound over the region assumed, which the run stays in."""
    s = load_session(None, ["duration_s=1.6"])
    rob = run_session(s, "diarc").report["robust"]
    ap = rob["a_priori"]
    assert ap["region_closes"] is False and ap["loop_gain"] > 1
    assert "region assumed" in ap["notes"][0]
    assert ap["dz1_max_m_s"] < ap["region_dz1_m_s"] and ap["within_bound"] is True
    assert rob["theorem1"]["a_priori"]["bound_m"] == ap["bound_m"] > ap["z1_max_m"]


def test_the_a_priori_h_counts_the_state_region_and_the_compensation_form():
    """h at the region is above h along the desired trajectory, by terms that depend on the
    compensation form: with a desired form the friction row adds at most 2 A_f,max beyond the
    linear terms, which are (k1 (M_max - M_min) + B_max) E for desired_velocity and
    sup |k1 M - B| E for full desired compensation."""
    from motor_twin.control.robust import rigid_theorem1
    from motor_twin.control.trajectory import default_trajectory

    th = {f: rigid_theorem1(load_session(None, CLOSING + [f"controller.compensation={f}"]),
                            default_trajectory(load_session(None, CLOSING)), True)
          for f in ("desired", "desired_velocity", "state")}
    s = load_session(None, CLOSING)
    extra = s.controller.dc_max
    for t in th.values():
        assert t.h[1] > t.h_desired + extra
    assert th["desired_velocity"].h[1] != pytest.approx(th["state"].h[1], rel=1e-3)
    lo, hi = s.controller.bounds.as_lists()
    k1 = s.controller.k1
    for form, slope in (("desired_velocity", k1 * (hi[0] - lo[0]) + hi[1]),
                        ("desired", max(k1 * hi[0] - lo[1], hi[1] - k1 * lo[0]))):
        t = th[form]
        beyond = t.h[1] - (t.h_desired + extra + slope * t.region_m_s)
        assert 0.0 < beyond <= 2.0 * hi[2] + 1e-9, form


def test_a_random_disturbance_and_parameters_outside_the_box_are_not_covered():
    rnd = load_session(None, ["duration_s=0.5", "motor.disturbances=[{kind: random, amplitude: 3, bandwidth_hz: 20}]"])
    th1 = run_session(rnd, "diarc").report["robust"]["theorem1"]
    assert th1["covered"] is False and "random" in th1["not_covered_because"]
    out = load_session(None, ["duration_s=0.5", "motor.within_bounds=false", "motor.mass=5.0"])
    th1 = run_session(out, "diarc").report["robust"]["theorem1"]
    assert th1["covered"] is False and "mass 5 outside" in th1["not_covered_because"]
    sti = load_session("configs/stiction.yaml", ["duration_s=0.5"])
    th1 = run_session(sti, "diarc").report["robust"]["theorem1"]
    assert th1["covered"] is False and "stiction" in th1["not_covered_because"]


# ---- n = 3: the rate-limited terms of P3 ---------------------------------------------------

def test_the_n3_bound_counts_the_rate_limited_estimate_terms():
    """At n = 3 the current channel's h includes L_max theta_dot_M sup ||d alpha_2 / d theta_hat||
    (P3): doubling the rate limit moves the bound; a bound wider than the motion is reported
    as saying nothing. (With the configured k3, (28) fails over the box: a stiffer current
    loop here; tests/test_theorem1_order_n.py checks the term against sampled points.)"""
    base = ["trajectory.cycles=1", "duration_s=0.5", "controller.k3=5"]
    one = run_session(load_session("configs/electrical.yaml", base), "diarc").report["robust"]
    two = run_session(load_session("configs/electrical.yaml", base + ["controller.estimator.rate_limit=2000"]),
                      "diarc").report["robust"]
    assert one["rate_limit"] == 1000.0 and one["rate_terms"][2] > 0
    assert one["rate_terms"][:2] == [0.0, 0.0]                 # alpha_1 = x1d' - k1 z1 has no theta_hat
    assert two["rate_terms"][2] > one["rate_terms"][2] and two["h_max"][2] > one["h_max"][2]
    assert two["bound_m"] > one["bound_m"]
    assert any("says nothing" in n for n in one["notes"]) == (one["bound_m"] >= 0.4)


def test_the_report_says_which_a_priori_bound_is_over_omega():
    """Both the rigid and the order-n bound take every unknown at its worst in the box."""
    rigid = run_session(load_session(None, ["duration_s=0.5"]), "diarc").report["robust"]
    assert rigid["theorem1"]["a_priori"]["over_omega"] is True
    el = run_session(load_session("configs/electrical.yaml", ["trajectory.cycles=1", "duration_s=0.5",
                                                              "controller.k3=5"]), "diarc").report["robust"]
    assert el["theorem1"]["a_priori"]["over_omega"] is True and el["over_omega"] is True
    assert not any(n.startswith("not over Omega") for n in el["notes"])
