"""The general design (Lemma 2 derived from a declaration) against the hand-written n = 2 law."""

from __future__ import annotations

import pytest

from drivers.direct import DirectDrive
from motor_twin.config import load_session
from motor_twin.control.general.build import build_general
from motor_twin.control.general.derive import derive
from motor_twin.control.general.system import Channel, DeclarationError, Parameter, System, parse
from motor_twin.control.registry import build_controller
from motor_twin.plant.motor import LinearMotor
from motor_twin.control.trajectory import default_trajectory

CYCLES = 6000   # 3 s at 2 kHz: the first move, a dwell and the way back


def _closed_loop_pair(session, kind, share_estimates):
    """Drive the plant with the hand-written law; feed the general one the same inputs.

    With ``share_estimates`` the general law gets the hand-written law's theta_hat and
    dc_hat before every step (same measurements, same estimates); otherwise it keeps
    its own estimator, which must then evolve identically.
    """
    hand = build_controller(session, default_trajectory(session), kind)
    gen = build_general(session, default_trajectory(session), kind)
    plant = LinearMotor(session.motor, session.encoder, session.period_s, session.seed)
    drive = DirectDrive(plant, session.period_s)
    du, dth, u_max = 0.0, 0.0, 0.0
    for k in range(CYCLES):
        t = k * session.period_s
        x, f = drive.read(t)
        if share_estimates:
            gen.theta[:] = hand.theta
            gen.dc[1] = hand.dc_hat
        ug = gen.step(t, x, f)
        uh = hand.step(t, x, f)
        du = max(du, abs(ug - uh))
        u_max = max(u_max, abs(uh))
        dth = max(dth, max(abs(a - b) for a, b in zip(gen.theta, hand.theta)))
        drive.write(uh)
    return du, dth, u_max


@pytest.mark.parametrize("kind", ["diarc", "iarc"])
def test_general_design_reproduces_the_n2_law(kind):
    session = load_session(None, ["motor.ripple.amplitude=2.5",
                                  "motor.disturbances=[{kind: step, at_s: 1.0, value: 15.0}]"])
    du, _, u_max = _closed_loop_pair(session, kind, share_estimates=True)
    assert u_max > 50.0                      # the comparison saw real commands
    assert du < 1e-9, f"general law differs from the hand-written one by {du:g} N"


def test_general_estimator_reproduces_the_n2_estimator():
    session = load_session(None)
    _, dth, _ = _closed_loop_pair(session, "diarc", share_estimates=False)
    assert dth < 1e-9


def test_general_darc_reproduces_the_n2_darc():
    session = load_session(None)
    hand = build_controller(session, default_trajectory(session), "darc")
    gen = build_general(session, default_trajectory(session), "darc")
    plant = LinearMotor(session.motor, session.encoder, session.period_s, session.seed)
    drive = DirectDrive(plant, session.period_s)
    du = 0.0
    for k in range(CYCLES):
        t = k * session.period_s
        x, f = drive.read(t)
        gen.theta[:] = hand.theta
        du = max(du, abs(gen.step(t, x, f) - hand.step(t, x, f)))
        drive.write(hand.u)
    assert du < 1e-9


def _toy(**over):
    ch = dict(state="x", rhs="b*y + a*x", inertia=1.0, sensor="position")
    ch.update(over)
    return System("toy", (Channel(**ch), Channel("y", "u", sensor="reported")),
                  (Parameter("a", -1.0, 1.0, 0.0), Parameter("b", 0.5, 2.0, 1.0)))


def test_declaration_accepts_the_b_form_and_derives_its_recursion():
    d = derive(_toy())
    assert len(d.alpha) == 2 and d.rows == [0]          # only channel 1 has unknowns


@pytest.mark.parametrize("over, message", [
    ({"rhs": "b*y + a*x*y"}, "one parameter"),           # gain depends on the state
    ({"rhs": "b*y + a*a*x"}, "linear in the parameters"),
    ({"rhs": "b*y + u"}, "strict feedback"),
    ({"rhs": "b*y + q*x"}, "unknown name"),
    ({"inertia": "a"}, "positive"),                       # a's bounds include 0
])
def test_declaration_rejects_what_is_not_form_1(over, message):
    with pytest.raises(DeclarationError, match=message):
        parse(_toy(**over))


@pytest.mark.parametrize("entries, blocks", [
    ([(0, 0), (0, 1), (0, 2), (0, 3), (0, None), (1, 4), (1, 5), (1, 6), (1, None)], True),   # the motor
    ([(0, 0), (0, 2), (0, None), (1, 1), (1, 2), (1, None)], False),                          # shared column
])
def test_generated_ls_step_is_the_ls_update(entries, blocks):
    """rls.py's written-out step against (39), (42), (43) in matrix form."""
    import numpy as np

    from motor_twin.control.general.rls import compile_rls

    rng = np.random.default_rng(3)
    p = 1 + max(c for _, c in entries if c is not None)
    rows = 1 + max(r for r, _ in entries)
    G = np.zeros((p, p))
    if blocks:                                   # block diagonal, as (42) keeps it
        for r in range(rows):
            idx = [c for r2, c in entries if r2 == r and c is not None]
            A = rng.normal(size=(len(idx), len(idx)))
            G[np.ix_(idx, idx)] = A @ A.T + np.eye(len(idx))
    else:
        A = rng.normal(size=(p, p))
        G = A @ A.T + np.eye(p)
    v = rng.normal(size=len(entries)).tolist()
    th = rng.normal(size=p).tolist()
    F = np.zeros((rows, p))
    y = np.zeros(rows)
    for (r, c), val in zip(entries, v):
        if c is None:
            y[r] = val
        else:
            F[r, c] = val
    dt, grow = 5e-4, 1.0005
    gain, covariance, trace, _ = compile_rls(p, entries, blocks)
    g = G.tolist()
    eps, fro2, norm, zeta, q = gain(g, v, th, dt)
    eps_ref = F @ np.array(th) - y
    norm_ref = 1.0 + dt * np.trace(F @ G @ F.T)
    assert np.allclose(eps, eps_ref) and np.isclose(fro2, (F ** 2).sum()) and np.isclose(norm, norm_ref)
    assert np.allclose(zeta, -G @ F.T @ eps_ref / norm_ref)
    covariance(g, q, dt / norm, grow)
    G_ref = grow * (G - dt / norm_ref * (G @ F.T) @ (F @ G))
    assert np.allclose(np.array(g), G_ref, rtol=1e-12, atol=1e-12)
    assert np.isclose(trace(g), np.trace(G_ref))
