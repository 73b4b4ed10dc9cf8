"""motor-twin sweep: expansion, the Parquet table, summary, report, interruption and rerun."""

from __future__ import annotations

import math

import pyarrow.parquet as pq
import pytest

from motor_twin.cli import main
from motor_twin.sweep.runner import execute
from motor_twin.sweep.spec import load_sweep
from motor_twin.sweep.summary import html_report, summarize

from terminal import assert_within_columns

SWEEP = """\
base: {base}
samples: 3
seed: 5
batch: 2
axes:
  motor.mass: {{uniform: [2.0, 4.0]}}
  motor.ripple.amplitude: [0.0, 2.5]
  controller.kind: [diarc, darc]
report: {{heatmap: [motor.mass, motor.ripple.amplitude]}}
"""


@pytest.fixture
def sweep_file(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("duration_s: 1.5\nmotor:\n  disturbances: [{kind: step, at_s: 0.8, value: 15}]\n")
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP.format(base="base.yaml"))
    return path


def test_runs_are_grid_times_samples_and_samples_do_not_depend_on_the_grid(sweep_file, tmp_path):
    sw = load_sweep(sweep_file)
    runs = sw.runs()
    assert len(runs) == 3 * 2 * 2
    assert sorted(r.run for r in runs) == list(range(12))
    masses = {r.sample: r.values["motor.mass"] for r in runs}
    assert len(set(masses.values())) == 3 and all(2.0 <= m <= 4.0 for m in masses.values())
    # the same sample draws the same mass with one grid axis fewer, and on another load
    other = tmp_path / "other.yaml"
    other.write_text(SWEEP.format(base="base.yaml").replace("  controller.kind: [diarc, darc]\n", ""))
    again = {r.sample: r.values["motor.mass"] for r in load_sweep(other).runs()}
    assert again == masses
    assert {r.sample: r.values["motor.mass"] for r in load_sweep(sweep_file).runs()} == masses


def test_sweep_writes_one_row_per_run_with_named_columns(sweep_file, tmp_path, capsys):
    out = tmp_path / "r.parquet"
    report = tmp_path / "r.html"
    assert main(["sweep", str(sweep_file), "-o", str(out), "--report", str(report), "--no-progress"]) == 0
    t = pq.read_table(out)
    assert t.num_rows == 12
    for col in ("sample", "motor.mass", "motor.ripple.amplitude", "controller", "e_rms_m", "e_final_max_m",
                "mass_final", "mass_err_pct", "t1_within_bound", "pe_cycle_cond", "pe_move_cond"):
        assert col in t.column_names
    assert sorted(t.column("run").to_pylist()) == list(range(12))
    assert set(t.column("controller").to_pylist()) == {"diarc", "darc"}
    text = capsys.readouterr().out
    assert "12 runs done on this machine" in text and "worst diarc" in text and "DIARC does not win in" in text
    assert_within_columns(text, out, report)
    page = report.read_text()
    assert "<svg" in page and "Worst cases" in page
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "") and "https://" not in page
    # the heat map's axis values are the swept ones
    assert "motor.ripple.amplitude" in page


def test_a_rerun_skips_what_is_done_and_an_interrupted_sweep_keeps_finished_batches(sweep_file, tmp_path):
    full = tmp_path / "full.parquet"
    part = tmp_path / "part.parquet"
    sw = load_sweep(sweep_file)
    ref = execute(sw, str(full), progress=False)
    assert ref["new"] == 12 and not ref["interrupted"]
    again = execute(sw, str(full), progress=False)
    assert again["new"] == 0 and again["skipped"] == 12 and again["table"].num_rows == 12

    def stop_after_two(new):
        if new >= 4:
            raise KeyboardInterrupt

    cut = execute(sw, str(part), progress=False, on_batch=stop_after_two)
    assert cut["interrupted"] and cut["table"].num_rows == 4          # two batches of 2 kept
    rest = execute(sw, str(part), progress=False)
    assert rest["new"] == 8 and rest["skipped"] == 4
    assert _by_run(rest["table"]) == _by_run(ref["table"])


def _by_run(table):
    cols = [c for c in table.column_names if c != "engine"]
    rows = table.select(cols).to_pylist()
    return {r["run"]: {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in rows}


def test_summary_finds_worst_case_and_where_diarc_does_not_win(sweep_file, tmp_path):
    sw = load_sweep(sweep_file)
    t = execute(sw, str(tmp_path / "s.parquet"), progress=False)["table"]
    s = summarize(t, sw.keys)
    rows = t.to_pylist()
    for kind in ("diarc", "darc"):
        mine = [r for r in rows if r["controller"] == kind]
        assert s["per"][kind]["worst"] == max(r["e_rms_m"] for r in mine)
        assert s["per"][kind]["runs"] == 6
    scenarios = {}
    for r in rows:
        scenarios.setdefault((r["sample"], r["motor.ripple.amplitude"]), {})[r["controller"]] = r["e_rms_m"]
    lost = sum(1 for v in scenarios.values() if v["darc"] < v["diarc"])
    assert len(s["diarc_losses"]) == lost and s["scenarios"] == 6
    assert "<svg" in html_report(t, sw, s)


def test_a_run_whose_settings_are_refused_gets_an_error_row(tmp_path):
    base = tmp_path / "b.yaml"
    base.write_text("duration_s: 0.5\n")
    path = tmp_path / "s.yaml"
    # each value is fine alone; together the mass leaves the (narrowed) bounds
    path.write_text("base: b.yaml\naxes:\n  motor.mass: [2.0, 3.5]\n  controller.bounds.mass: [[1.25, 4.25], [1.25, 3.0]]\n")
    t = execute(load_sweep(path), str(tmp_path / "e.parquet"), progress=False)["table"]
    errors = [e for e in t.column("error").to_pylist() if e]
    assert t.num_rows == 4 and len(errors) == 1 and "controller.bounds.mass" in errors[0]


@pytest.mark.parametrize("text, message", [
    ("samples: 2\nfoo: 1\n", "foo: unknown key; allowed here: base, samples, seed, batch, axes, report"),
    ("axes:\n  motor.mas: [1, 2]\n", "axes.motor.mas: value 1: motor.mas: unknown key"),
    ("samples: 2\naxes:\n  motor.mass: {uniform: [1.0, 3.0]}\n",
     "axes.motor.mass: value 1.0: controller.bounds.mass: [1.25, 4.25] does not contain the nominal motor.mass 1"),
    ("samples: 2\naxes:\n  motor.mass: {uniform: [3.0, 2.0]}\n", "axes.motor.mass.uniform: expected low < high"),
    ("axes:\n  motor.mass: {uniform: [2.0, 3.0]}\n", "samples: random axes need samples >= 1"),
    ("samples: -1\n", "samples: expected an integer in [0, 10000000], got -1"),
    ("axes:\n  controller.kind: [diarc, lqr]\n", "axes.controller.kind: value 'lqr': controller.kind: 'lqr' is not allowed"),
    ("base: nowhere.yaml\n", "base: 'nowhere.yaml': no such session file"),
    ("axes:\n  motor.mass: {normal: [2, 1]}\n", "axes.motor.mass: unknown 'normal'"),
    ("report: {heatmap: [motor.mass, motor.coulomb]}\n", "report.heatmap: expected two different axes of this sweep"),
    ("axes: [1, 2]\n", "axes: expected a mapping of dotted config keys to axes"),
])
def test_bad_sweep_files_get_one_line_naming_the_key_and_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["sweep", str(path), "-o", str(tmp_path / "x.parquet"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.parquet").exists()


def test_a_results_file_of_another_sweep_is_refused(sweep_file, tmp_path, capsys):
    out = tmp_path / "r.parquet"
    assert main(["sweep", str(sweep_file), "-o", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["sweep", str(sweep_file), "--set", "motor.offset=3", "-o", str(out), "--no-progress"]) == 2
    assert "holds the results of another sweep" in capsys.readouterr().err
    assert pq.read_table(out).num_rows == 12                        # left as it was


def test_axes_of_any_kind_lists_of_disturbances_rates_and_controllers(tmp_path):
    """Grid values that are lists of mappings (disturbance kinds) land as JSON cells; rates,
    gains drawn on a log scale, integers and choices keep their types."""
    (tmp_path / "b.yaml").write_text("duration_s: 0.6\n")
    path = tmp_path / "s.yaml"
    path.write_text(
        "base: b.yaml\nsamples: 2\nseed: 4\naxes:\n"
        "  motor.disturbances: [[], [{kind: sine, amplitude: 5, frequency_hz: 3}], [{kind: random, amplitude: 2, bandwidth_hz: 30}]]\n"
        "  rate_hz: [1000, 2000]\n"
        "  controller.ks2: {loguniform: [100, 1000]}\n"
        "  seed: {randint: [1, 9]}\n"
        "  controller.kind: {choice: [diarc, pid]}\n")
    t = execute(load_sweep(path), str(tmp_path / "a.parquet"), progress=False)["table"]
    assert t.num_rows == 2 * 3 * 2
    assert str(t.schema.field("motor.disturbances").type) == "string"
    assert str(t.schema.field("rate_hz").type) == "int64" and str(t.schema.field("seed").type) == "int64"
    assert str(t.schema.field("controller.ks2").type) == "double"
    rows = t.to_pylist()
    assert {r["motor.disturbances"] for r in rows} == {"[]", '[{"amplitude": 5, "frequency_hz": 3, "kind": "sine"}]',
                                                       '[{"amplitude": 2, "bandwidth_hz": 30, "kind": "random"}]'}
    assert all(r["error"] is None and r["e_rms_m"] > 0 for r in rows)
    assert all(r["controller"] == r["controller.kind"] for r in rows)
    assert all(100 <= r["controller.ks2"] <= 1000 for r in rows)


def test_progress_line_on_a_terminal():
    import io

    from motor_twin.sweep.runner import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    bar = Progress(10, 2, out)
    bar.add(3)
    bar.close()
    text = out.getvalue()
    assert "2/10 runs" in text and "5/10 runs" in text and text.endswith("\n")
    quiet = io.StringIO()
    Progress(10, 0, quiet).add(5)
    assert quiet.getvalue() == ""


def test_ctrl_c_in_the_command_keeps_the_table_and_says_how_to_finish(sweep_file, tmp_path, capsys, monkeypatch):
    import motor_twin.sweep.runner as runner

    real = runner.run_batch_task
    calls = []

    def interrupt_on_third(items, threads=None):
        calls.append(len(items))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(items, threads)

    monkeypatch.setattr(runner, "run_batch_task", interrupt_on_third)
    out = tmp_path / "r.parquet"
    # in this process, where the third batch raises it (worker processes: test_sweep_workers.py)
    assert main(["sweep", str(sweep_file), "-o", str(out), "--no-progress", "--workers", "1"]) == 130
    err = capsys.readouterr().err
    assert "interrupted: 4 of 12 runs kept" in err and "run the same command again" in err
    assert pq.read_table(out).num_rows == 4
    monkeypatch.setattr(runner, "run_batch_task", real)
    assert main(["sweep", str(sweep_file), "-o", str(out), "--no-progress"]) == 0
    assert "8 runs done on this machine, 4 already in" in capsys.readouterr().out


def test_sweep_with_a_health_store_appends_every_run_as_a_session_of_its_axis(tmp_path, capsys):
    from motor_twin.health.store import HealthStore

    base = tmp_path / "base.yaml"
    base.write_text("duration_s: 2.0\n")
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {base.name}\nbatch: 2\naxes:\n  health.temperature_C: [22.0, 31.0]\n"
                    "  controller.kind: [diarc, darc, pid]\n")
    out, store = tmp_path / "r.parquet", tmp_path / "h.db"
    args = ["sweep", str(path), "-o", str(out), "--no-progress", "--health", str(store), "--set", "health.axis=x"]
    assert main(args) == 0
    assert "4 health records appended to" in capsys.readouterr().out
    with HealthStore.open_existing(store) as s:
        recs = s.records()
    # every run with estimates is a session of axis x (PID has none), in run order, with its conditions
    assert [(r.axis, r.controller, r.session, r.temperature_C) for r in recs] == [
        ("x", "darc", 1, 22.0), ("x", "darc", 2, 31.0), ("x", "diarc", 1, 22.0), ("x", "diarc", 2, 31.0)]
    table = {(r["controller"], r["health.temperature_C"]): r for r in pq.read_table(out).to_pylist()}
    for r in recs:
        row = table[(r.controller, r.temperature_C)]
        assert r.source == "sweep" and r.ended == "completed" and r.e_rms_m == pytest.approx(row["e_rms_m"], rel=1e-6)
        for e in r.estimates:
            assert e.value == pytest.approx(row[f"{e.name}_final"], rel=1e-9) and e.identified
            assert math.isfinite(e.se) == (r.controller == "diarc")      # DARC: a fixed gain, no covariance
    assert main(args) == 0                       # a rerun runs nothing, so appends nothing
    with HealthStore.open_existing(store) as s:
        assert s.count() == 4
    assert main(["health", str(store)]) == 0     # the store reads back: baselines still collecting


def test_sweep_health_needs_one_axis_name_before_it_runs(tmp_path, capsys):
    base = tmp_path / "base.yaml"
    base.write_text("duration_s: 1.0\n")
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {base.name}\naxes:\n  controller.kind: [diarc]\n")
    rc = main(["sweep", str(path), "-o", str(tmp_path / "r.parquet"), "--no-progress", "--health",
               str(tmp_path / "h.db")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "health.axis" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "h.db").exists() and not (tmp_path / "r.parquet").exists()


def test_a_sweep_over_the_electrical_motor_runs_in_the_batch_engine_with_the_scalar_rows(tmp_path, capsys):
    """The electrical motor's sessions take the batch engine's derived loop: the sweep names
    no run in the scalar loop, and each table row holds its session's scalar row, every column."""
    from motor_twin.batch.engine import row_columns, scalar_row
    from motor_twin.config import load_session
    from motor_twin.runtime.session import run_session

    base = tmp_path / "electrical.yaml"
    base.write_text(open("configs/electrical.yaml").read() + "duration_s: 1.0\n")
    path = tmp_path / "sweep.yaml"
    path.write_text("base: electrical.yaml\nseed: 2\naxes:\n  motor.resistance: [3.5, 5.0]\n"
                    "  controller.kind: [diarc, iarc, darc]\n")
    out = tmp_path / "r.parquet"
    assert main(["sweep", str(path), "-o", str(out), "--no-progress", "--workers", "1"]) == 0
    assert "scalar loop" not in capsys.readouterr().out
    table = pq.read_table(out).to_pylist()
    assert len(table) == 6 and {r["engine"] for r in table} == {"batch"}
    for r in table:
        kind = r["controller.kind"]
        ref = scalar_row(load_session(str(base), [f"motor.resistance={r['motor.resistance']}"]), kind,
                         scalar=run_session)
        for c in row_columns():
            a, b = r[c], ref[c]
            if c == "engine":
                continue
            if isinstance(b, float) and math.isnan(b):
                assert a is None or math.isnan(a), (kind, c, a)
            elif isinstance(b, float):
                assert a == b or a == pytest.approx(b, rel=1e-12, abs=0.0), (kind, c, a, b)
            else:
                assert a == b, (kind, c, a, b)


def test_an_electrical_sweep_with_health_records_runs_in_the_batch_engine_with_the_scalar_records(tmp_path, capsys):
    """Health records no longer send the electrical motor to the scalar loop: the sweep names
    no run there, every row is the batch engine's, and each stored record is the record of
    the session's scalar run, every field."""
    from health_records import record_differences
    from motor_twin.config import load_session
    from motor_twin.health.life import record_of_run
    from motor_twin.health.store import HealthStore
    from motor_twin.runtime.session import run_session

    base = tmp_path / "electrical.yaml"
    base.write_text(open("configs/electrical.yaml").read() + "duration_s: 1.5\n")
    path = tmp_path / "sweep.yaml"
    path.write_text("base: electrical.yaml\nseed: 2\naxes:\n  motor.resistance: [3.5, 5.0]\n"
                    "  controller.kind: [diarc, iarc, darc]\n")
    out, store = tmp_path / "r.parquet", tmp_path / "h.db"
    assert main(["sweep", str(path), "-o", str(out), "--no-progress", "--workers", "1", "--health", str(store),
                 "--set", "health.axis=coil"]) == 0
    printed = capsys.readouterr().out
    assert "scalar loop" not in printed and "6 health records appended to" in printed
    assert {r["engine"] for r in pq.read_table(out).to_pylist()} == {"batch"}
    with HealthStore.open_existing(store) as s:
        recs = s.records()
    assert len(recs) == 6
    for rec in recs:
        resistance = rec.estimates[5].true
        assert resistance in (3.5, 5.0)
        session = load_session(str(base), [f"motor.resistance={resistance}", "health.axis=coil",
                                           f"controller.kind={rec.controller}"])
        ref = record_of_run(session, rec.controller, ("scalar", run_session(session, rec.controller)))
        assert record_differences(rec, ref, rel=1e-12) == [], rec.controller
        assert len(rec.estimates) == 7 and rec.source == "sweep" and rec.axis == "coil"


def test_a_run_of_plain_axes_is_the_session_built_from_its_data_and_refused_as_it_would_be(tmp_path):
    # a run whose axes are plain fields replaces them in the base session (built once): it
    # must be the very session --set builds, and a value that breaks a check between fields
    # (the box of Assumption 1 against the nominal Coulomb force) is refused with its words
    import copy

    from motor_twin.config import ConfigError, session_from_data, set_value

    (tmp_path / "base.yaml").write_text("duration_s: 0.4\n")
    (tmp_path / "sweep.yaml").write_text(
        "base: base.yaml\nsamples: 6\nseed: 4\naxes:\n  motor.coulomb: {uniform: [3.0, 9.0]}\n"
        "  controller.kind: [diarc, pid]\n  controller.estimator.kind: [least_squares, gradient]\n"
        "  seed: {randint: [1, 99]}\n")
    sw = load_sweep(tmp_path / "sweep.yaml")

    def from_data(values):
        d = copy.deepcopy(sw._base_data[0])
        for k, v in values.items():
            set_value(d, k, copy.deepcopy(v))
        return session_from_data(d, sw._base_data[1])

    runs = sw.runs()
    assert len(runs) == 24
    for r in runs:
        assert sw.session(r.values) == from_data(r.values)
    outside = dict(runs[0].values, **{"motor.coulomb": 19.0})
    with pytest.raises(ConfigError) as quick:
        sw.session(outside)
    with pytest.raises(ConfigError) as built:
        from_data(outside)
    assert str(quick.value) == str(built.value)
    assert "does not contain the nominal motor.coulomb 19" in str(quick.value)


@pytest.mark.parametrize("config", ["default", "electrical", "stiction", "xy", "gantry"])
def test_every_key_the_quick_path_takes_gives_the_session_built_from_its_data(config):
    """``session_with_values`` replaces a plain field in a built session; ``session_from_data``
    builds the session from its data. For every plain field of these sessions that the quick
    path accepts, set to another value (a number 3 % up, a flag flipped), both give the same
    session or the same refusal: a section whose building does more than convert its keys, or a
    check the quick path skips, shows up here, not as a sweep that silently ran another session."""
    import copy
    import dataclasses
    import enum
    from pathlib import Path

    from motor_twin.config import ConfigError, session_data, session_from_data, set_value
    from motor_twin.config.loader import session_with_values

    data, base_dir = session_data(Path(__file__).parent.parent / "configs" / f"{config}.yaml", [])
    session = session_from_data(copy.deepcopy(data), base_dir)

    def leaves(obj, prefix):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                yield from leaves(value, prefix + f.name + ".")
            elif isinstance(value, (bool, int, float, str, enum.Enum)) or value is None:
                yield prefix + f.name, value.value if isinstance(value, enum.Enum) else value

    def other(value):
        if isinstance(value, bool):
            return not value
        if isinstance(value, int):
            return value + 1
        if isinstance(value, float):
            return value * 1.03 if value else 0.01
        return value

    def outcome(build):
        try:
            return build()
        except ConfigError as exc:
            return f"refused: {exc}"

    compared = refused = 0
    for key, value in leaves(session, ""):
        new = other(value)
        quick = outcome(lambda: session_with_values(session, {key: new}))
        if quick is None:
            continue
        d = copy.deepcopy(data)
        set_value(d, key, new)
        assert quick == outcome(lambda: session_from_data(d, base_dir)), key
        compared += 1
        refused += isinstance(quick, str)
    if session.axes:     # shared keys are merged into every axis by the build: all left to it
        assert compared == 0
    else:
        assert compared >= 20 and compared > refused
