"""The derived design's generated session loop (batch/kernel_derived.py) against the scalar loop.

Electrical (n = 3) sessions under DIARC, IARC and DARC over the sweep axis kinds that apply to
the electrical motor: the tracking metrics, the final estimates of the 7 parameters, the true
parameters, the estimators' counters (covariance resets, freezes, rate-limited steps) and the
Theorem 1 cells of a sweep row (the a priori bound (29) over Omega, checked on z1, z2) must
be those of the session's own scalar run, to a relative 1e-12 (both evaluate the same
generated functions and step functions; what is left is the order of the metrics' sums).
"""

from __future__ import annotations

import math

import pytest

from motor_twin.batch.engine import scalar_row
from motor_twin.batch.pack_derived import run_derived, tracking_metrics
from motor_twin.config import load_session
from motor_twin.runtime.session import run_session

ELECTRICAL = "configs/electrical.yaml"
SHORT = ["duration_s=1.0"]
AGREE = 1e-12
KINDS = ("diarc", "iarc", "darc")

ELECTRICAL_KINDS = {
    "default": [],
    "winding parameters inside the box": ["motor.inductance=0.006", "motor.resistance=5.5", "motor.back_emf=45"],
    "payload change": ["motor.payload_change={at_s: 0.6, mass: 3.8}"],
    "ripple and a step disturbance": ["motor.ripple={amplitude: 2.5, period: 0.06}",
                                      "motor.disturbances=[{kind: step, at_s: 0.5, value: 15}]"],
    "random disturbance (seeded)": ["seed=7", "motor.disturbances=[{kind: random, amplitude: 3, bandwidth_hz: 20}]"],
    "gains": ["controller.k3=4", "controller.ks3=2", "controller.gamma_d3=1000"],
    "estimator gradient": ["controller.estimator.kind=gradient"],
    "sine trajectory": ["trajectory.kind=sine", "trajectory.frequency_hz=1.5"],
    "tight voltage limit": ["motor.voltage_limit=60"],
}
# a rate limit and a covariance floor tight enough that every counter moves
COUNTED = ["controller.estimator.rate_limit=20", "controller.estimator.rho1=5", "controller.estimator.rho_max=2000"]


class _ScalarCounts:
    """Resets (42), freezes (44) and rate-limited steps (4), counted on the scalar derived
    estimators and on DARC's projection step."""

    def __init__(self, monkeypatch):
        from motor_twin.control.general import controller, estimator

        self.resets = self.frozen = self.rate_limited = 0
        count = self
        adapt = controller.adapt_step

        def adapt_step(*args):
            limited, projected = adapt(*args)
            count.rate_limited += limited
            return limited, projected

        monkeypatch.setattr(controller, "adapt_step", adapt_step)
        for cls in (estimator.GeneralLeastSquares, estimator.GeneralGradient):
            self._count_updates(monkeypatch, cls)

    def _count_updates(self, monkeypatch, cls):
        update = cls.update
        count = self

        def counted(est, reg):
            est.frozen = est.rate_limited = False
            resets = est.resets
            update(est, reg)
            count.frozen += bool(est.frozen)
            count.rate_limited += bool(est.rate_limited)
            count.resets += est.resets - resets

        monkeypatch.setattr(cls, "update", counted)

    def take(self):
        out = (self.resets, self.frozen, self.rate_limited)
        self.resets = self.frozen = self.rate_limited = 0
        return out


def _close(a, b):
    return math.isclose(a, b, rel_tol=AGREE, abs_tol=0.0) or (math.isnan(a) and math.isnan(b))


def _mismatches(loop, session, kind, result):
    """What differs between the loop's results and the scalar run ``result`` of ``session``:
    metrics, estimates, truth and the Theorem 1 cells of the sweep row."""
    report = result.report
    bad = []
    row = scalar_row(session, kind, result)
    for key, value in loop["theorem1"].items():
        ref = row[key]
        same = _close(value, ref) if isinstance(value, float) and isinstance(ref, float) else value == ref
        if not same:
            bad.append(f"{key}: {value!r} vs {ref!r}")
    for key, value in tracking_metrics(loop).items():
        if not _close(value, report["metrics"][key]):
            bad.append(f"{key}: {value!r} vs {report['metrics'][key]!r}")
    p = report["parameters"]
    for name, a, b in zip(p["names"], loop["theta"], p["final"]):
        if not _close(float(a), b):
            bad.append(f"{name}_final: {a!r} vs {b!r}")
    for name, a, b in zip(p["names"], loop["truth"], p["true"]):
        if not _close(float(a), b):
            bad.append(f"{name}_true: {a!r} vs {b!r}")
    if len(loop["theta"]) != len(p["final"]):
        bad.append(f"{len(loop['theta'])} estimates vs {len(p['final'])}")
    return bad


@pytest.mark.parametrize("case", list(ELECTRICAL_KINDS))
def test_the_generated_loop_gives_the_scalar_runs_results(case):
    session = load_session(ELECTRICAL, SHORT + ELECTRICAL_KINDS[case])
    loops = run_derived([(session, k) for k in KINDS])
    for kind, loop in zip(KINDS, loops):
        assert _mismatches(loop, session, kind, run_session(session, kind)) == [], f"{case} / {kind}"
        assert len(loop["theta"]) == 7 and loop["no_kkt"] == 0
        assert loop["z1sq"] > 0 and math.isfinite(loop["z1sq"])


def _counters_and_rows_match(session, case, monkeypatch) -> list:
    """Each kind's loop against its scalar run: the counters (resets, freezes, rate-limited
    steps) counted on the scalar estimators, and every compared field; the loops."""
    loops = run_derived([(session, k) for k in KINDS])
    counts = _ScalarCounts(monkeypatch)
    seen = 0
    for kind, loop in zip(KINDS, loops):
        result = run_session(session, kind)
        mine = (loop["resets"], loop["frozen"], loop["rate_limited"])
        assert mine == counts.take(), f"{case} / {kind}: loop (resets, freezes, rate-limited) {mine}"
        assert _mismatches(loop, session, kind, result) == [], f"{case} / {kind}"
        seen += sum(mine)
    assert seen > 0                    # the comparison saw counters that moved
    return loops


@pytest.mark.parametrize("case", ["default", "estimator gradient", "gains"])
def test_the_generated_loops_counters_match_the_scalar_estimators(case, monkeypatch):
    _counters_and_rows_match(load_session(ELECTRICAL, SHORT + ELECTRICAL_KINDS[case] + COUNTED), case, monkeypatch)


def test_a_changed_session_changes_the_loops_results():
    """The comparison can fail: another winding resistance gives other estimates and metrics."""
    a = load_session(ELECTRICAL, SHORT)
    b = load_session(ELECTRICAL, SHORT + ["motor.resistance=6"])
    (loop,) = run_derived([(b, "diarc")])
    bad = _mismatches(loop, a, "diarc", run_session(a, "diarc"))
    assert any(d.startswith("resistance_true") for d in bad) and any(d.startswith("e_rms_m") for d in bad)


# the rigid motor under controller.design: general (n = 2): the same loop, with the rigid
# Theorem 1 section (the run-time check from the lumped uncertainty h, the a priori check of (29))
RIGID = SHORT + ["controller.design=general"]
RIGID_KINDS = {
    "default": [],
    "estimator gradient": ["controller.estimator.kind=gradient"],
    "stiction": ["motor.friction_model=stiction"],
    "desired-velocity compensation": ["controller.compensation=desired_velocity"],
}


@pytest.mark.parametrize("case", list(RIGID_KINDS))
def test_the_generated_loops_counters_and_theorem1_on_the_rigid_motor_match_the_scalar_runs(case, monkeypatch):
    for loop in _counters_and_rows_match(load_session(None, RIGID + RIGID_KINDS[case] + COUNTED), case, monkeypatch):
        assert len(loop["theta"]) == 4 and loop["no_kkt"] == 0
        assert {"t1_h_max_N", "t1_margin", "t1ap_within_bound", "t1ap_z1_bound_m"} <= set(loop["theorem1"])
