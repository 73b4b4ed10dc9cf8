"""controller.compensation: desired (default) | state, hand-written and derived laws alike."""

from __future__ import annotations

import pytest

from motor_twin.config import ConfigError, load_session
from motor_twin.runtime.session import run_session

SHORT = ["duration_s=2"]


@pytest.mark.parametrize("kind", ["diarc", "darc"])
def test_state_compensation_is_the_derived_state_form(kind):
    """The hand-written law with regressors at x2 = x1d' + dz1 is the general design derived
    with compensation='state' (sympy, eq. 20 as written): the same run, to round-off."""
    hand = run_session(load_session(None, SHORT + ["controller.compensation=state"]), kind).report
    derived = run_session(load_session(None, SHORT + ["controller.compensation=state",
                                                      "controller.design=general"]), kind).report
    for key in ("e_rms_m", "e_final_max_m", "e_max_m"):
        assert hand["metrics"][key] == pytest.approx(derived["metrics"][key], rel=1e-6)


def test_state_compensation_changes_the_run_and_desired_is_the_default():
    default = run_session(load_session(None, SHORT), "diarc").report
    desired = run_session(load_session(None, SHORT + ["controller.compensation=desired"]), "diarc").report
    state = run_session(load_session(None, SHORT + ["controller.compensation=state"]), "diarc").report
    assert default["metrics"] == desired["metrics"]
    assert state["metrics"]["e_rms_m"] != desired["metrics"]["e_rms_m"]


def test_bad_compensation_names_the_key():
    with pytest.raises(ConfigError, match="controller.compensation: 'actual' is not allowed; choose one of desired, state"):
        load_session(None, ["controller.compensation=actual"])
