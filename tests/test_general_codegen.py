"""The derived design as generated source: the same floats plain and compiled, one source for both.

The scalar derived controller runs the functions exec'd from the design's generated module
(control/general/codegen.py); the batch side compiles that module with numba
(batch/derived.py). Agreement by construction needs the two to evaluate the same IEEE
operations: checked here bit for bit over many argument vectors, for every function the
electrical motor's design generates (laws, desired chain, regressors, the sampled rows, the
least-squares and gradient steps of its estimator).
"""

from __future__ import annotations

import inspect
import random
from pathlib import Path

import numpy as np
import pytest

from motor_twin.batch.derived import compiled_functions
from motor_twin.cli import main
from motor_twin.config import load_session
from motor_twin.control.general.build import build_general, compiled_design
from motor_twin.control.general.sampled import sampled_rows
from motor_twin.control.trajectory import default_trajectory

from terminal import assert_within_columns

CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "electrical.yaml")


@pytest.fixture(scope="module")
def session():
    return load_session(CONFIG)


def _arguments(rng, count):
    """Signed values over five decades, as a state, an estimate or a time can be."""
    return [rng.uniform(-1.0, 1.0) * 10.0 ** rng.uniform(-4.0, 1.0) for _ in range(count)]


@pytest.mark.parametrize("compensation", ["desired", "desired_velocity", "state"])
def test_every_generated_function_gives_the_same_floats_compiled_and_plain(session, tmp_path, monkeypatch,
                                                                             compensation):
    monkeypatch.setenv("MOTOR_TWIN_DERIVED_DIR", str(tmp_path))
    design = compiled_design(session, compensation, with_direct=True)
    sources = [design.source, sampled_rows(design, session.period_s).source]
    rng = random.Random(23)
    checked = 0
    for source in sources:
        plain = source.load()
        fast = compiled_functions(source)
        assert set(fast) == set(source.functions) and fast
        for name, fn in fast.items():
            count = len(inspect.signature(plain[name]).parameters)
            for _ in range(1500):
                args = _arguments(rng, count)
                a, b = plain[name](*args), fn(*args)
                assert [float(v) for v in a] == [float(v) for v in b], (name, args)
                checked += 1
    assert checked >= 8 * 1500
    assert list(tmp_path.glob("motor_twin_derived_*.py")), "the generated module is kept as a file for numba's cache"


def _estimator_step_source(kind):
    """The generated module of the scalar estimator's step, as the controller builds it (the
    step is generated for the regressor's layout at the first update)."""
    s = load_session(CONFIG, [f"controller.estimator.kind={kind}"])
    ctrl = build_general(s, default_trajectory(s), "diarc")
    est = ctrl.estimator
    est.update(ctrl.regressor)
    source = est.rls_source if kind == "least_squares" else est.gradient_source
    return est, ctrl.regressor, source


def _covariance_like(rng, p, blocks):
    """A symmetric positive definite Gamma with the block structure the motor's rows keep."""
    g = np.zeros((p, p))
    for idx in blocks:
        a = np.array([_arguments(rng, len(idx)) for _ in idx])
        g[np.ix_(idx, idx)] = a @ a.T + np.eye(len(idx)) * 10.0 ** rng.uniform(-3.0, 3.0)
    return g


@pytest.mark.parametrize("kind", ["least_squares", "gradient"])
def test_the_estimator_step_gives_the_same_floats_compiled_and_plain(tmp_path, monkeypatch, kind):
    """The scalar estimator's step (nested lists) and the same module compiled by numba (arrays,
    as a kernel holds Gamma) give the same eps, ||F||^2, Gamma tau and, for least squares, the
    same updated Gamma, bit for bit, at the electrical motor's p = 7."""
    monkeypatch.setenv("MOTOR_TWIN_DERIVED_DIR", str(tmp_path))
    est, reg, source = _estimator_step_source(kind)
    assert est._gain.__code__.co_filename == f"<derived design {source.digest()}>"
    assert "**" not in source.text()
    p = est.p
    assert p == 7
    # the motor's rows (mechanical, electrical) touch disjoint parameters: Gamma is block diagonal
    blocks = [list(sup) for sup in reg.supports]
    assert sorted(j for sup in blocks for j in sup) == list(range(p))
    plain, fast = source.load(), compiled_functions(source)
    assert set(fast) == set(source.functions)
    rng = random.Random(7)
    for _ in range(400):
        g = _covariance_like(rng, p, blocks)
        v = _arguments(rng, len(reg.entries) + 1)
        th = _arguments(rng, p)
        dt = 10.0 ** rng.uniform(-5.0, -2.0)
        if kind == "gradient":
            a = plain["gen_gradient_gain"](g.tolist(), v, th, dt)
            b = fast["gen_gradient_gain"](g, np.array(v), np.array(th), dt)
            assert [list(a[0]), a[1], list(a[2])] == [list(b[0]), b[1], list(b[2])]
            continue
        gl = g.tolist()
        a = plain["gen_rls_gain"](gl, v, th, dt)
        b = fast["gen_rls_gain"](g, np.array(v), np.array(th), dt)
        assert [list(a[0]), a[1], a[2], list(a[3]), list(a[4])] == [list(b[0]), b[1], b[2], list(b[3]), list(b[4])]
        grow = 1.0 + 10.0 ** rng.uniform(-6.0, -2.0)
        plain["gen_rls_covariance"](gl, a[4], dt / a[2], grow)
        fast["gen_rls_covariance"](g, b[4], dt / b[2], grow)
        assert gl == g.tolist()
        assert plain["gen_rls_trace"](gl) == fast["gen_rls_trace"](g)


def test_the_scalar_derived_controller_runs_the_generated_module(session):
    """The laws the controller calls are the generated module's functions, not a second copy."""
    ctrl = build_general(session, default_trajectory(session), "diarc")
    design = compiled_design(session, session.controller.compensation, with_direct=False)
    assert ctrl._law.__code__.co_filename == f"<derived design {design.source.digest()}>"
    assert "def gen_step_law(" in design.source.text()
    assert "**" not in design.source.text()        # integer powers written as products


def test_a_sweep_of_the_derived_design_on_the_rigid_motor_runs_in_the_batch_engine(tmp_path, capsys):
    """The derived design on the rigid motor has its compiled loop: the sweep names no run in
    the scalar loop and every row says ``engine: batch``."""
    import pyarrow.parquet as pq

    (tmp_path / "base.yaml").write_text("duration_s: 0.2\ncontroller: {design: general}\n")
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("base: base.yaml\nsamples: 1\nseed: 1\naxes:\n  controller.kind: [diarc, iarc, darc]\n")
    out = tmp_path / "r.parquet"
    assert main(["sweep", str(sweep), "-o", str(out), "--no-progress", "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert "scalar loop" not in text
    assert [r["engine"] for r in pq.read_table(out).to_pylist()] == ["batch"] * 3
    assert_within_columns(text, tmp_path)
