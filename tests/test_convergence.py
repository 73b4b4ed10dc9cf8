"""Theorem 2 measured: on a persistently exciting trajectory with parametric uncertainty only,
the parameter error decays exponentially after the transient, and z1 goes to the encoder's
floor.

For least squares with exponential forgetting alpha (42), Gamma^-1 theta_tilde decays as
exp(-alpha t) while Gamma stays bounded under PE, so the rate the fit finds should be the
forgetting factor: that is what makes the test able to fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from motor_twin.config import load_session
from motor_twin.control.convergence import fit_decay
from motor_twin.runtime.session import run_session


def test_fit_decay_recovers_a_known_rate_above_a_floor():
    t = np.arange(0, 8.0, 5e-4)
    rng = np.random.default_rng(3)
    e = np.where(t < 0.5, 0.5, 0.5 * np.exp(-1.7 * (t - 0.5))) * np.cos(40.0 * t) ** 2 + 1e-5 * rng.random(len(t))
    fit = fit_decay(t, e)
    assert fit["rate_per_s"] == pytest.approx(1.7, rel=0.03)
    assert fit["residual"] < 0.1 and fit["from_s"] < fit["to_s"]


@pytest.mark.parametrize("kind", ["diarc", "iarc"])
def test_the_sine_sessions_parameter_error_decays_at_the_forgetting_rate(kind):
    s = load_session("configs/sine.yaml", [])
    rep = run_session(s, kind).report
    assert rep["excitation"]["persistently_exciting"] is True
    conv = rep["convergence"]
    assert conv["theorem2_applies"] is True
    rates = conv["rate_per_s"]
    assert set(rates) == {"mass", "viscous", "coulomb", "offset"} and all(r > 0 for r in rates.values())
    norm = conv["norm"]
    assert norm["rate_per_s"] == pytest.approx(s.controller.estimator.forgetting, rel=0.2)
    assert norm["residual"] < 0.2 and norm["to_s"] - norm["from_s"] > 2.0
    # z1 -> 0 up to the quantization floor over the last cycle
    assert conv["z1_final_max_m"] <= 3 * conv["encoder_resolution_m"]


def test_twice_the_forgetting_gives_twice_the_rate():
    s = load_session("configs/sine.yaml", ["controller.estimator.forgetting=2.0"])
    norm = run_session(s, "diarc").report["convergence"]["norm"]
    assert norm["rate_per_s"] == pytest.approx(2.0, rel=0.2) and norm["residual"] < 0.2


def test_without_persistent_excitation_no_rate_is_claimed():
    s = load_session(None, ["trajectory.distance=1.0", "trajectory.v_max=0.2", "trajectory.cycles=1"])
    conv = run_session(s, "diarc").report["convergence"]
    assert conv["rate_per_s"] is None and conv["theorem2_applies"] is False
    assert "not persistently exciting" in conv["not_applicable_because"]
