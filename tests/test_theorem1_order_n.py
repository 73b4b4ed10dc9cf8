"""Theorem 1 a priori at n = 3 (the electrical motor) over the box Omega and a state region.

The bound h_i on the lumped term must hold at every point of Omega x region: checked against
the lumped term computed here independently, from the law's own alpha_i and the true
system, m_i z_i' - b_i z_(i+1) + (k_is1 + k_is2) z_i, at many sampled points (corners of the
box included) with the estimates' rate at P3's limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from motor_twin.config import load_session
from motor_twin.control.assumptions import design_delta_N
from motor_twin.control.general.build import compiled_design, gains, parameter_names
from motor_twin.control.robust import order_n_theorem1
from motor_twin.control.trajectory import default_trajectory
from motor_twin.runtime.session import run_session

CONFIG = "configs/electrical.yaml"
# A design with a narrow box around the twin's truth, a stiffer current loop (so that (28)
# holds over the whole box) and a design delta on the force channel.
NARROW = ["controller.bounds={mass: [2.6, 2.9], viscous: [10.5, 12], coulomb: [6, 6.5], offset: [4, 6], "
          "inductance: [0.0038, 0.0042], resistance: [3.8, 4.2], back_emf: [49, 51]}",
          "controller.initial={mass: 2.75, viscous: 11.25, coulomb: 6.25, offset: 5, inductance: 0.004, "
          "resistance: 4, back_emf: 50}",
          "controller.k3=5", "controller.dc_max=5", "controller.dc3_max=1", "controller.delta_N=3"]
SHORT = ["trajectory.cycles=1", "duration_s=0.5"]


def _lumped_samples(session, region, count, rng):
    """|m_i z_i' - b_i z_(i+1) + (k_is1 + k_is2) z_i| at ``count`` random points of Omega x
    {|z| <= region} x the trajectory, theta_hat' of norm theta_dot_M (P3) and dc_hat' = 0
    (its term is (28)'s coupling, not h's)."""
    c = session.controller
    d = compiled_design(session).derivation
    ps = d.parsed
    n, th, x = ps.system.n, list(d.theta), list(d.x)
    names = parameter_names(session)
    lo, hi = (np.array(v) for v in c.bounds.as_lists(names))
    k, ks, _, dm = gains(session)
    delta = [0.0, design_delta_N(session), 0.0]
    truth = [sp.Symbol(f"T_{s.name}") for s in th]
    rate = [sp.Symbol(f"R_{s.name}") for s in th]
    dl = [sp.Symbol(f"D_{i}") for i in range(n)]
    zs = [sp.Symbol(f"Z_{i}") for i in range(n)]
    to_true = dict(zip(th, truth))
    consts = dict(ps.constants)
    consts.update(dict(zip(d.k, k)))
    consts.update(dict(zip(d.ks, ks)))
    # the true system: m_i x_i' = b_i x_(i+1) + rest_i(x, theta) + Delta_i
    u = d.alpha[-1]
    nxt = x[1:] + [u]
    xdot = [(sp.sympify(ch.gain) * nx + sp.sympify(ch.rest).xreplace(to_true) + dl[i])
            / sp.sympify(ch.inertia).xreplace(to_true) for i, (ch, nx) in enumerate(zip(ps.channels, nxt))]
    exprs = []
    for i, ch in enumerate(ps.channels):
        a_prev = d.yd[0] if i == 0 else d.alpha[i - 1]
        a_dot = (sum(sp.diff(a_prev, x[l]) * xdot[l] for l in range(n))
                 + sum(sp.diff(a_prev, d.yd[j]) * d.yd[j + 1] for j in range(n))
                 + sum(sp.diff(a_prev, p) * r for p, r in zip(th, rate)))
        z_next = (x[i + 1] - d.alpha[i]) if i + 1 < n else sp.Integer(0)
        m_i = sp.sympify(ch.inertia).xreplace(to_true)
        exprs.append(m_i * (xdot[i] - a_dot) - sp.sympify(ch.gain) * z_next + (d.k[i] + d.ks[i]) * d.z[i])
    in_z = {x[0]: d.yd[0] + zs[0]}
    for l in range(1, n):
        in_z[x[l]] = zs[l] + d.alpha[l - 1].xreplace(in_z)
    exprs = [e.xreplace(in_z).xreplace(consts) for e in exprs]
    grads = [[sp.diff(d.alpha[1], p).xreplace(in_z).xreplace(consts) for p in th]]
    args = [*zs, *th, *truth, *rate, *d.dc, *dl, *d.yd, ps.t]
    fn = sp.lambdify(args, exprs, "numpy")
    grad = sp.lambdify(args, grads[0], "numpy")

    traj = default_trajectory(session)
    ts = rng.uniform(0.0, traj.duration_s, count)
    yd = np.array([list(traj.at(float(t)))[: n + 1] for t in ts]).T

    def in_box():
        corner = rng.random(count) < 0.5                 # half the points at corners of the box
        pick = np.where(rng.random((len(th), count)) < 0.5, lo[:, None], hi[:, None])
        inner = lo[:, None] + (hi - lo)[:, None] * rng.random((len(th), count))
        return np.where(corner, pick, inner)

    def signs(scale, rows):
        return np.asarray(scale, float)[:, None] * np.where(rng.random((rows, count)) < 0.5, -1.0, 1.0) * \
            np.where(rng.random((rows, count)) < 0.7, 1.0, rng.random((rows, count)))

    z = signs(region, n)
    est, tru = in_box(), in_box()
    dc = signs(dm, n)
    dd = signs(delta, n)
    # theta_hat' at the rate limit, along the gradient of alpha_2 (where its term is largest)
    g = np.array([np.broadcast_to(v, (count,)) for v in
                  grad(*z, *est, *tru, *np.zeros((len(th), count)), *dc, *dd, *yd, ts)])
    norm = np.linalg.norm(g, axis=0)
    r = c.estimator.rate_limit * np.where(rng.random(count) < 0.5, 1.0, -1.0) * g / np.where(norm > 0, norm, 1.0)
    vals = fn(*z, *est, *tru, *r, *dc, *dd, *yd, ts)
    return [np.max(np.abs(np.broadcast_to(v, (count,)))) for v in vals]


@pytest.mark.parametrize("compensation", ["desired_velocity", "desired", "state"])
def test_h_over_omega_is_at_least_the_lumped_term_anywhere_in_the_box_and_the_region(compensation):
    s = load_session(CONFIG, NARROW + [f"controller.compensation={compensation}"])
    region = [2e-6, 2e-4, 0.02]
    th1 = order_n_theorem1(s, default_trajectory(s), True, region=region)
    assert th1.over_omega and th1.lambda_v > 0
    sup = _lumped_samples(s, region, 20000, np.random.default_rng(7))
    assert sup[0] == pytest.approx(0.0, abs=1e-6) and th1.h[0] == 0.0     # x' = v exactly
    for i in (1, 2):
        assert sup[i] <= th1.h[i], (i, sup[i], th1.h[i])
        assert sup[i] > 0.2 * th1.h[i]           # the samples reach a real part of the bound


def test_the_rate_terms_are_over_the_box_and_at_p3s_limit():
    """theta_dot_M m_3 sup ||d alpha_2 / d theta_hat||: doubling the rate limit doubles the
    term; it is at least what the sampled points give with the rate at the limit."""
    s1 = load_session(CONFIG, NARROW)
    one = order_n_theorem1(s1, default_trajectory(s1), True, region=[2e-6, 2e-4, 0.02])
    s2 = load_session(CONFIG, NARROW + ["controller.estimator.rate_limit=2000"])
    two = order_n_theorem1(s2, default_trajectory(s2), True, region=[2e-6, 2e-4, 0.02])
    assert one.rate_terms[:2] == [0.0, 0.0] and one.rate_terms[2] > 0
    assert two.rate_terms[2] == pytest.approx(2.0 * one.rate_terms[2], rel=1e-12)
    assert two.h[2] - one.h[2] == pytest.approx(one.rate_terms[2], rel=1e-9)


def test_a_run_at_a_corner_of_omega_stays_within_the_a_priori_bound():
    corner = ["motor.mass=2.9", "motor.viscous=10.5", "motor.coulomb=6.5", "motor.offset=4",
              "motor.inductance=0.0042", "motor.resistance=3.8", "motor.back_emf=51"]
    rob = run_session(load_session(CONFIG, NARROW + SHORT + corner), "diarc").report["robust"]
    th1 = rob["theorem1"]
    assert th1["covered"] is True
    assert rob["over_omega"] is True and th1["a_priori"]["over_omega"] is True
    assert rob["lambda_v_1_s"] > 0 and math.isfinite(rob["bound_m"])
    assert rob["z1_max_m"] <= rob["bound_m"] and rob["z1_max_m"] <= rob["region_z"][0]
    assert rob["z2_max_m_s"] <= rob["region_z"][1]
    assert rob["within_bound"] is True and th1["a_priori"]["within_bound"] is True


def test_the_default_electrical_design_is_reported_without_a_bound_and_says_where_28_fails():
    """With the configured gains (28) cannot be met at the box's corner of largest
    inductance: the report says so and gives no bound, rather than one at the truth."""
    rob = run_session(load_session(CONFIG, SHORT), "diarc").report["robust"]
    assert rob["over_omega"] is True and rob["lambda_v_1_s"] <= 0
    assert rob["bound_m"] == math.inf and rob["within_bound"] is False
    assert any("fails at the corner L = 0.008" in note for note in rob["notes"])
    assert any("says nothing" in note for note in rob["notes"])
