"""The batch engine against the scalar reference loop, over a sample of every kind of sweep.

Each session of a batch must give the same row (metrics, final estimates and errors,
Theorem 1 and excitation figures) as its own scalar run, to a relative 1e-12: both step the
same compiled plant (plant/step.py), and the kernel's laws keep the scalar code's operand
order. What is left is the order of the metrics' sums (the report sums recorded arrays with
numpy, the kernel as it runs), about 1e-14.
"""

from __future__ import annotations

import math

import pytest

from motor_twin.batch.engine import compare_rows, run_many, scalar_row
from motor_twin.batch.pack import supported
from motor_twin.config import load_session
from motor_twin.runtime.session import run_session
from test_theorem1_order_n import NARROW

SHORT = ["duration_s=2.5"]
# one move, then at rest with a short window: the estimator's online monitor sees its window
# empty and leaves friction uninformed before the end
DWELL = ["trajectory.cycles=1", "trajectory.dwell_s=3", "controller.estimator.pe_window_s=0.5"]

# one or two samples of each kind of axis a sweep can have
SWEEP_KINDS = {
    "default": [],
    "motor parameters inside the box": ["motor.mass=3.9", "motor.viscous=6", "motor.coulomb=9"],
    "motor parameters outside the box": ["motor.within_bounds=false", "motor.mass=5.0", "motor.coulomb=12"],
    "bounds widened": ["motor.mass=5.0", "controller.bounds.mass=[1.25, 6]"],
    "payload change": ["motor.payload_change={at_s: 1.2, mass: 3.8}"],
    "ripple with a harmonic and a step": ["motor.ripple={amplitude: 2.5, period: 0.06, harmonics: [{order: 3, amplitude: 1, phase: 0.3}]}",
                                           "motor.disturbances=[{kind: step, at_s: 1.1, value: 15}]"],
    "constant and sine disturbance": ["motor.disturbances=[{kind: constant, value: -4}, {kind: sine, amplitude: 10, frequency_hz: 2}]"],
    "random disturbance (seeded)": ["seed=7", "motor.disturbances=[{kind: random, amplitude: 3, bandwidth_hz: 20}]"],
    "gains": ["controller.k1=150", "controller.k2=600", "controller.ks2=200", "controller.gamma_d=1e5"],
    "rate 1 kHz": ["rate_hz=1000"],
    "estimator gradient": ["controller.estimator.kind=gradient"],
    "estimator forgetting and gate": ["controller.estimator.forgetting=0.3", "controller.estimator.min_speed=0.05"],
    "atan friction model": ["motor.friction_shape=atan"],
    "sine trajectory": ["trajectory.kind=sine", "trajectory.frequency_hz=1.5"],
    "multisine trajectory": ["trajectory.kind=multisine"],
    "initial estimates at the bounds": ["controller.initial={mass: 1.25, viscous: 17.5, coulomb: 2.5, offset: 50}"],
    "state compensation": ["controller.compensation=state"],
    "desired-velocity compensation": ["controller.compensation=desired_velocity"],
    "full desired compensation with a payload": ["controller.compensation=desired",
                                                  "motor.payload_change={at_s: 1.2, mass: 3.8}"],
    "tight force limit": ["motor.force_limit=40"],
    "stiction": ["motor.friction_model=stiction"],
    "stiction and a sine disturbance": ["motor.friction_model=stiction", "motor.static_friction=12",
                                        "motor.disturbances=[{kind: sine, amplitude: 10, frequency_hz: 2}]"],
    "one move, then at rest (estimates left uninformed)": DWELL,
}
AGREE = 1e-12


@pytest.mark.parametrize("case", list(SWEEP_KINDS))
def test_batch_rows_match_scalar_runs(case):
    session = load_session(None, SHORT + SWEEP_KINDS[case])
    kinds = ("diarc", "iarc", "darc", "pid")
    rows = run_many([(session, k) for k in kinds])
    for kind, row in zip(kinds, rows):
        assert row["engine"] == "batch"
        ref = scalar_row(session, kind, scalar=run_session)
        assert ref["engine"] == "scalar"
        assert compare_rows(row, ref, rel=AGREE) == [], f"{case} / {kind}"
        assert row["e_rms_m"] > 0 and math.isfinite(row["e_rms_m"])


def test_batch_rows_and_health_records_carry_the_online_excitation_monitor():
    """The estimator's online window (control/online_excitation.py) runs in the kernel: the
    rows carry what the scalar rows do (which estimates the data no longer informed, since
    when), and so does a sweep's health record."""
    from motor_twin.health.life import record_of_run, run_sessions
    from motor_twin.health.record import from_run

    s = load_session(None, SHORT + DWELL)
    (row,) = run_many([(s, "diarc")])
    ref = scalar_row(s, "diarc", scalar=run_session)
    assert row["engine"] == "batch" and row["pe_online_uninformed"] == ref["pe_online_uninformed"] != ""
    for name in ("viscous", "coulomb"):
        assert 0.6 < row[f"{name}_uninformed_since_s"] < 2.5
        assert row[f"{name}_uninformed_since_s"] == ref[f"{name}_uninformed_since_s"]
        assert row[f"{name}_informed"] == pytest.approx(ref[f"{name}_informed"], rel=AGREE)
    assert row["pe_online_weak_directions"] == ref["pe_online_weak_directions"] >= 1
    (batch,) = run_sessions([(s, "diarc")])
    assert batch[0] == "batch"
    rb = record_of_run(s, "diarc", batch)
    rs = from_run(s, run_session(s, "diarc"), "a", wall_s=0.0)
    assert [(e.informed, e.uninformed_since_s) for e in rb.estimates] == \
        [(e.informed, e.uninformed_since_s) for e in rs.estimates]
    assert any(e.informed is False for e in rb.estimates)


def test_many_different_sessions_in_one_batch_keep_their_own_results():
    """Sessions of different kinds side by side in one kernel call: no state leaks between rows."""
    cases = ["default", "random disturbance (seeded)", "sine trajectory", "payload change", "gains"]
    items = [(load_session(None, SHORT + SWEEP_KINDS[c]), k) for c in cases for k in ("diarc", "darc")]
    together = run_many(items)
    for (s, k), row in zip(items, together):
        assert compare_rows(row, run_many([(s, k)])[0], rel=1e-12) == []


def test_comparison_detects_a_different_session():
    """The check above is not vacuous: a 10 % heavier motor gives a row that differs."""
    a = run_many([(load_session(None, SHORT), "diarc")])[0]
    b = run_many([(load_session(None, SHORT + ["motor.mass=3.025"]), "diarc")])[0]
    diff = compare_rows(a, b, rel=0.01)
    assert any(d.startswith("mass_true") for d in diff) and any(d.startswith("e_rms_m") for d in diff)


# the electrical motor (n = 3, the derived design's generated loop): long enough for windows of
# pe_window_s (2 s) to slide, so the verdict of (47) over all seven parameters has windows
ELECTRICAL = "configs/electrical.yaml"
ELECTRICAL_SHORT = ["duration_s=3.0"]
ELECTRICAL_KINDS = {
    "default": [],
    "estimator gradient": ["controller.estimator.kind=gradient"],
    "random disturbance (seeded) and a step": ["seed=7", "motor.disturbances=[{kind: random, amplitude: 3, "
                                               "bandwidth_hz: 20}, {kind: step, at_s: 1.1, value: 15}]"],
    "sine trajectory, winding parameters inside the box": ["trajectory.kind=sine", "trajectory.frequency_hz=1.5",
                                                           "motor.inductance=0.006", "motor.resistance=5.5"],
    # (28) holds over this box, so the run-time check of V with z3 runs; the step above the
    # design's delta trips it, after the payload's jump in V
    "a box where (28) holds, a payload change and a step above delta": NARROW + [
        "motor.payload_change={at_s: 0.6, mass: 2.85}", "motor.disturbances=[{kind: step, at_s: 1.5, value: 170}]"],
}


@pytest.mark.parametrize("case", list(ELECTRICAL_KINDS))
def test_electrical_batch_rows_match_scalar_runs(case):
    """Every cell of an electrical session's row from the batch engine (no scalar loop handed
    in: none may be needed) is its scalar run's, the seven parameters, the online monitor and
    the excitation verdict included."""
    session = load_session(ELECTRICAL, ELECTRICAL_SHORT + ELECTRICAL_KINDS[case])
    kinds = ("diarc", "iarc", "darc")
    rows = run_many([(session, k) for k in kinds])
    for kind, row in zip(kinds, rows):
        assert row["engine"] == "batch"
        ref = scalar_row(session, kind, scalar=run_session)
        assert set(row) == set(ref)
        assert compare_rows(row, ref, rel=AGREE) == [], f"{case} / {kind}"
        assert math.isfinite(row["inductance_final"]) and math.isfinite(row["pe_move_cond"])
        if kind != "darc":
            assert math.isfinite(row["pe_kappa_min"]) and math.isfinite(row["back_emf_informed"])
        if "delta" in case:
            assert math.isfinite(row["t1_tripped_at_s"]) and row["t1_margin"] < 0


def _derived_and_scalar_records(session):
    """(kind, the record read off the derived loop's output, the scalar run's record) for
    DIARC, IARC and DARC, each of which the derived loop ran."""
    from motor_twin.health.life import record_of_run, run_sessions

    kinds = ("diarc", "iarc", "darc")
    outputs = run_sessions([(session, k) for k in kinds])
    assert [how for how, _ in outputs] == ["derived"] * 3
    return [(kind, record_of_run(session, kind, out, wall_s=0.0),
             record_of_run(session, kind, ("scalar", run_session(session, kind)), wall_s=0.0))
            for kind, out in zip(kinds, outputs)]


@pytest.mark.parametrize("case", ["default", "estimator gradient"])
def test_electrical_health_records_from_the_batch_engine_are_the_scalar_runs_records(case):
    """A health record read off the derived loop's output (a sweep's, a simulated life's) is
    the record of the session's scalar run, every field: the seven parameters by name with
    their standard errors (least squares) and what the online monitor said at the end."""
    from health_records import record_differences

    session = load_session(ELECTRICAL, ELECTRICAL_SHORT + ELECTRICAL_KINDS[case] + ["health.axis=coil"])
    for kind, rb, rs in _derived_and_scalar_records(session):
        assert [e.name for e in rs.estimates] == ["mass", "viscous", "coulomb", "offset", "inductance",
                                                  "resistance", "back_emf"]
        assert record_differences(rb, rs, rel=AGREE) == [], f"{case} / {kind}"
        with_se = kind != "darc" and case == "default"
        assert all(math.isfinite(e.se) == with_se for e in rb.estimates), (case, kind)
        assert all((e.informed is None) == (kind == "darc") for e in rb.estimates), (case, kind)


def test_only_a_realtime_clock_keeps_a_session_out_of_the_compiled_loops():
    """A realtime session's result depends on the machine's timing, which no batch computing
    ahead of the clock reproduces; the derived design on the rigid motor has a compiled loop."""
    assert supported(load_session(None, SHORT + ["clock=realtime"]), "diarc") == "clock realtime"
    s = load_session(None, SHORT + ["controller.design=general"])
    assert [supported(s, k) for k in ("diarc", "iarc", "darc", "pid")] == [None] * 4
    (row,) = run_many([(s, "diarc")], batch=False, scalar=run_session)
    assert row["engine"] == "scalar"


# the derived design on the rigid motor (controller.design: general, n = 2): its generated loop
# with the n = 2 Theorem 1 section the hand kernel computes (the lumped uncertainty h of the
# compensation form, the run-time check, the a priori check of (29))
RIGID_DERIVED_KINDS = {
    "default": [],
    "stiction": SWEEP_KINDS["stiction"],
    "state compensation": SWEEP_KINDS["state compensation"],
    "full desired compensation with a payload": SWEEP_KINDS["full desired compensation with a payload"],
}


@pytest.mark.parametrize("case", list(RIGID_DERIVED_KINDS))
def test_derived_design_rows_on_the_rigid_motor_match_scalar_runs(case):
    """Every cell of a rigid session's row under ``controller.design: general`` from the batch
    engine (no scalar loop handed in: none may be needed) is its scalar run's, the Theorem 1
    section at n = 2, the online monitor and the excitation included; PID, the hand-written
    law in both, runs in the kernel."""
    from motor_twin.batch.pack import runs_derived

    session = load_session(None, SHORT + ["controller.design=general"] + RIGID_DERIVED_KINDS[case])
    kinds = ("diarc", "iarc", "darc", "pid")
    raw: list = []
    rows = run_many([(session, k) for k in kinds], raw=raw)
    assert [how for how, _ in raw] == ["derived"] * 3 + ["batch"]
    assert runs_derived(session, "diarc") and not runs_derived(session, "pid")
    for kind, row in zip(kinds, rows):
        assert row["engine"] == "batch"
        ref = scalar_row(session, kind, scalar=run_session)
        assert set(row) == set(ref)
        assert compare_rows(row, ref, rel=AGREE) == [], f"{case} / {kind}"
        if kind != "pid":
            assert math.isfinite(row["t1_h_max_N"]) and row["t1ap_lambda_v_1_s"] > 0
            assert row["t1_covered"] is not None and row["t1ap_within_bound"] is not None
            assert math.isfinite(row["pe_move_cond"])


def test_derived_design_health_records_on_the_rigid_motor_are_the_scalar_runs_records():
    """A health record read off the derived loop's output for a rigid session is the record of
    its scalar run, every field."""
    from health_records import record_differences

    session = load_session(None, SHORT + ["controller.design=general", "health.axis=x"])
    for kind, rb, rs in _derived_and_scalar_records(session):
        assert [e.name for e in rs.estimates] == ["mass", "viscous", "coulomb", "offset"]
        assert record_differences(rb, rs, rel=AGREE) == [], kind


def test_theorem1_a_priori_at_n2_and_a_case_that_violates_28():
    """(28)-(29) from the configured bounds and gains at n = 2, in the scalar report and the
    batch row alike; with k1 k2 < 1/4 the matrix M_s of (28) is not positive: no bound, and
    the report says within_bound: false while the run-time check (22) still holds."""
    good = load_session(None, SHORT)
    rep = run_session(good, "diarc").report["robust"]["a_priori"]
    assert rep["lambda_v_1_s"] > 0 and rep["within_bound"] is True
    assert rep["z1_bound_m"] > rep["z1_max_m"]
    bad = load_session(None, SHORT + ["controller.k1=0.1", "controller.k2=1"])
    rb = run_session(bad, "diarc").report["robust"]
    assert rb["a_priori"]["lambda_v_1_s"] <= 0 and rb["a_priori"]["within_bound"] is False
    assert rb["a_priori"]["z1_bound_m"] == math.inf
    (row_good, row_bad) = run_many([(good, "diarc"), (bad, "diarc")])
    assert row_good["t1ap_within_bound"] is True and row_bad["t1ap_within_bound"] is False
    assert row_good["t1ap_lambda_v_1_s"] == pytest.approx(rep["lambda_v_1_s"])


@pytest.mark.parametrize("overrides", [[], ["motor.mass=3.9", "controller.k1=120", "controller.ks2=80"],
                                       ["motor.friction_shape=atan", "motor.ripple.amplitude=2.5",
                                        "trajectory.kind=sine"]])
@pytest.mark.parametrize("fast_term", [True, False])
def test_rigid_theorem1_written_out_equals_the_derived_design(overrides, fast_term):
    """Along the desired trajectory (z = 0) the rigid a priori h is the derived design's, up to
    what the derived walk's 1 ms samples miss between them (the rigid one is over the
    enclosure's segments, so at least the walk's and within 0.5 % of it here); the rigid bound
    then adds the state region and weights V by M_max (control/apriori_rigid.py), which the
    derived design's walk at the true parameters does not."""
    from motor_twin.control.robust import a_priori_theorem1, rigid_theorem1
    from motor_twin.control.trajectory import default_trajectory

    s = load_session(None, SHORT + overrides)
    tr = default_trajectory(s)
    hand, derived = rigid_theorem1(s, tr, fast_term), a_priori_theorem1(s, tr, fast_term)
    from motor_twin.control.assumptions import design_delta_N

    extra = (s.controller.dc_max if fast_term else 0.0) + design_delta_N(s)
    assert derived.h[1] <= hand.h_desired + extra <= derived.h[1] * (1.0 + 5e-3)
    assert hand.h[1] >= derived.h[1] and hand.inertia[1] == s.controller.bounds.mass[1]


class _ScalarCounts:
    """The counters the kernel keeps, counted on the scalar loop's own estimators and laws:
    covariance resets (42), windup freezes (44), rate-limited steps (4)."""

    def __init__(self, monkeypatch):
        from motor_twin.control import darc, estimator

        self.resets = self.frozen = self.rate_limited = 0
        count = self

        def counted(adapt):
            def adapt_step(*args):
                limited, projected = adapt(*args)
                count.rate_limited += limited
                return limited, projected
            return adapt_step

        monkeypatch.setattr(darc, "adapt_step", counted(darc.adapt_step))

        def counted_update(cls):
            update = cls.update

            def update_counted(est, reg):
                est.frozen = est.rate_limited = False
                resets = est.resets
                update(est, reg)
                count.frozen += est.frozen
                count.rate_limited += est.rate_limited
                count.resets += est.resets - resets
            monkeypatch.setattr(cls, "update", update_counted)

        counted_update(estimator.LeastSquaresEstimator)
        counted_update(estimator.GradientEstimator)

    def take(self):
        out = (self.resets, self.frozen, self.rate_limited)
        self.resets = self.frozen = self.rate_limited = 0
        return out


@pytest.mark.parametrize("case", ["default", "estimator forgetting and gate", "initial estimates at the bounds",
                                  "gains", "stiction"])
def test_the_estimators_counters_match_the_scalar_runs(case, monkeypatch):
    """Resets, freezes and rate-limited steps of the kernel's estimator against the scalar
    estimator's own, with a rate limit and a covariance floor tight enough that they occur;
    no projection failure in either."""
    from motor_twin.batch import kernel as K

    overrides = SHORT + SWEEP_KINDS[case] + ["controller.estimator.rate_limit=20", "controller.estimator.rho1=5",
                                             "controller.estimator.rho_max=2000"]
    session = load_session(None, overrides)
    kinds = ("diarc", "iarc", "darc")
    raw: list = []
    run_many([(session, k) for k in kinds], raw=raw)
    counts = _ScalarCounts(monkeypatch)
    seen = 0
    for kind, (engine, out) in zip(kinds, raw):
        assert engine == "batch"
        scalar_row(session, kind, scalar=run_session)
        kernel = (int(out[K.O_RESETS]), int(out[K.O_FROZEN]), int(out[K.O_RATE_LIMITED]))
        assert kernel == counts.take(), f"{case} / {kind}: kernel (resets, freezes, rate-limited) {kernel}"
        assert out[K.O_NO_KKT] == 0
        seen += sum(kernel)
    assert seen > 0                  # the comparison saw counters that moved


def test_a_projection_without_a_kkt_point_fails_both_paths_alike(monkeypatch):
    """With a Gamma that is not positive definite (which the configuration refuses, so it is
    put in behind its back) the projection at a face finds no KKT point: the scalar loop and
    the batch engine both stop with the same ArithmeticError, neither carries on with an
    update of zero."""
    from motor_twin.batch import pack
    from motor_twin.control import registry

    def indefinite(values, path):
        return [[-1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]

    monkeypatch.setattr(registry, "gamma_matrix", indefinite)
    monkeypatch.setattr(pack, "gamma_matrix", indefinite)
    session = load_session(None, SHORT + SWEEP_KINDS["initial estimates at the bounds"])
    with pytest.raises(ArithmeticError, match="no KKT point") as scalar:
        scalar_row(session, "darc", scalar=run_session)
    with pytest.raises(ArithmeticError, match="no KKT point") as batch:
        run_many([(session, "darc")])
    assert str(scalar.value) == str(batch.value)


def test_an_electrical_projection_without_a_kkt_point_fails_both_paths_alike(monkeypatch):
    """The same for the electrical motor's derived loop: an indefinite Gamma of the gradient
    estimator put in behind the configuration's back stops the scalar loop and the batch
    engine with the same ArithmeticError."""
    from motor_twin.control.general import build

    def indefinite(names, *args):
        return [[-1.0 if i == j else 0.0 for j in range(len(names))] for i in range(len(names))]

    monkeypatch.setattr(build, "_gamma_for", indefinite)
    session = load_session(ELECTRICAL, ["duration_s=1.0", "controller.estimator.kind=gradient",
                                        "controller.initial={mass: 1.25, viscous: 17.5, coulomb: 2.5, offset: 50, "
                                        "inductance: 0.002, resistance: 8.0, back_emf: 25.0}"])
    with pytest.raises(ArithmeticError, match="no KKT point") as scalar:
        scalar_row(session, "iarc", scalar=run_session)
    with pytest.raises(ArithmeticError, match="no KKT point") as batch:
        run_many([(session, "iarc")])
    assert str(scalar.value) == str(batch.value)
