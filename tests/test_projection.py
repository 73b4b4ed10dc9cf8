"""Lemma 1: the rate-limited projection law (3)-(5) keeps P1, P2 and P3 for any SPD Gamma."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from motor_twin.control.projection import adapt_step, proj, sat

LO = [1.25, 5.0, 2.5, -50.0]
HI = [4.25, 17.5, 10.0, 50.0]

finite = st.floats(-1e4, 1e4, allow_nan=False)


@st.composite
def spd(draw):
    a = np.array(draw(st.lists(st.floats(-3, 3), min_size=16, max_size=16))).reshape(4, 4)
    g = a @ a.T + draw(st.floats(0.01, 10.0)) * np.eye(4)
    return g.tolist()


@st.composite
def theta_in_box(draw):
    th = []
    for lo, hi in zip(LO, HI):
        # a fair share of points exactly on a face, where projection acts
        th.append(draw(st.sampled_from([lo, hi]) | st.floats(lo, hi)))
    return th


@settings(max_examples=300, deadline=None)
@given(theta_in_box(), spd(), st.lists(finite, min_size=4, max_size=4), st.floats(1e-3, 1e3),
       st.integers(1, 50))
def test_estimates_stay_in_bounds_and_rate_is_limited(theta, gamma, tau, rate_limit, steps):
    """P1 (box kept at every sample) and P3 (||theta_dot|| <= rate limit)."""
    th = list(theta)
    dt = 5e-4
    g = np.array(gamma)
    for _ in range(steps):
        zeta = (g @ np.array(tau)).tolist()
        before = list(th)
        adapt_step(th, zeta, gamma, LO, HI, rate_limit, dt)
        assert all(lo <= v <= hi for v, lo, hi in zip(th, LO, HI))
        rate = math.dist(th, before) / dt
        assert rate <= rate_limit * (1 + 1e-9) + 1e-13 * 50 / dt   # round-off of |theta| ~ 50


@settings(max_examples=300, deadline=None)
@given(theta_in_box(), spd(), st.lists(finite, min_size=4, max_size=4),
       st.lists(st.floats(0, 1), min_size=4, max_size=4))
def test_projection_property_p2(theta, gamma, tau, frac):
    """P2, eq. (6): theta_tilde' (Gamma^-1 Proj(Gamma tau) - tau) <= 0 for any true theta in the box."""
    g = np.array(gamma)
    zeta = (g @ np.array(tau)).tolist()
    z = np.array(proj(theta, zeta, gamma, LO, HI))
    true = np.array([lo + f * (hi - lo) for lo, hi, f in zip(LO, HI, frac)])
    theta_tilde = np.array(theta) - true
    value = theta_tilde @ (np.linalg.solve(g, z) - np.array(tau))
    scale = 1.0 + np.abs(theta_tilde) @ np.abs(np.array(tau))
    assert value <= 1e-9 * scale


def test_projection_is_identity_inside_and_blocks_outward_motion_on_a_face():
    gamma = [[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
    inside = [2.0, 10.0, 5.0, 0.0]
    zeta = [1.0, -2.0, 3.0, -4.0]
    assert proj(inside, zeta, gamma, LO, HI) == zeta
    on_top = [4.25, 10.0, 5.0, 0.0]                         # mass at its upper bound
    z = proj(on_top, [1.0, 1.0, 0.0, 0.0], gamma, LO, HI)
    assert abs(z[0]) < 1e-12                                # no outward motion
    inward = proj(on_top, [-1.0, 1.0, 0.0, 0.0], gamma, LO, HI)
    assert inward == [-1.0, 1.0, 0.0, 0.0]                  # inward motion is free


def test_sat_scales_to_the_rate_limit():
    z, limited = sat([3.0, 4.0], 1.0)
    assert limited and math.isclose(math.hypot(*z), 1.0)
    z, limited = sat([0.3, 0.4], 1.0)
    assert not limited and z == [0.3, 0.4]
