"""What a person sees of a multi-axis run: its Rerun recording (one entity tree per axis, the
XY path with its contour error, the gantry's skew, a layout with the path and each axis),
``inspect`` printing the figures the run printed, the HTML report's sections, and one health
record per axis. Lockstep runs: the figures are the same on every machine."""

import contextlib
import io
import json
from pathlib import Path

import pytest

from motor_twin.cli import main

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:          # argparse and the error mapping end this way
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def _figure_lines(text: str) -> list[str]:
    """The per-axis rows, the final estimates and the contour / skew lines of a table (not the
    loop lines: their wall-clock figures are the machine's)."""
    keep = ("x (diarc)", "y (diarc)", "y1 (diarc)", "y2 (diarc)", "contour error", "gantry skew")
    return [line for line in text.splitlines() if line.startswith(keep) and "cycles at" not in line]


@pytest.fixture(scope="module")
def xy_run(tmp_path_factory):
    """A short XY run (a quarter of the circle), recorded, with a health store."""
    d = tmp_path_factory.mktemp("xy")
    rrd, store = d / "xy.rrd", d / "health.db"
    code, out, err = _run(["run", str(CONFIGS / "xy.yaml"), "--in-process", "--set", "duration_s=0.45",
                           "--rerun", f"save={rrd}", "--health", str(store), "--report", str(d / "xy.json")])
    assert code == 0, err
    return {"dir": d, "rrd": rrd, "store": store, "out": out}


@pytest.fixture(scope="module")
def gantry_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("gantry")
    rrd = d / "g.rrd"
    code, out, err = _run(["run", str(CONFIGS / "gantry.yaml"), "--in-process", "--set", "duration_s=0.4",
                           "--rerun", f"save={rrd}"])
    assert code == 0, err
    return {"dir": d, "rrd": rrd, "out": out}


def _entities(path) -> set[str]:
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    return {chunk.entity_path for chunk in reader.stream(store=reader.recordings()[0])}


def test_an_xy_run_writes_a_recording_with_one_entity_tree_per_axis_and_the_path(xy_run):
    assert f"recording written to {xy_run['rrd']}" in xy_run["out"]
    entities = _entities(xy_run["rrd"])
    for axis in ("x", "y"):
        for path in ("tracking/z1_um", "tracking/position_m", "force_N", "internals/dc_hat_N",
                     "estimates/mass/estimate", "session", "session/summary"):
            assert f"/axes/{axis}/{path}" in entities, (axis, path)
    for path in ("/axes/info", "/axes/xy/desired_mm", "/axes/xy/actual_mm", "/axes/xy/contour_error_um"):
        assert path in entities, path
    assert "/axes/gantry/skew_um" not in entities


def test_inspect_of_an_xy_recording_prints_the_runs_per_axis_rows_and_contour_line(xy_run):
    code, out, err = _run(["inspect", str(xy_run["rrd"])])
    assert code == 0, err
    ran = _figure_lines(xy_run["out"])
    assert any(line.startswith("contour error (x, y on the circle") for line in ran)
    assert [line.split()[0] for line in ran[:2]] == ["x", "y"]
    assert _figure_lines(out) == ran          # the same digits, read back from the file


def test_inspect_of_a_gantry_recording_prints_the_runs_skew_line(gantry_run):
    code, out, err = _run(["inspect", str(gantry_run["rrd"])])
    assert code == 0, err
    ran = _figure_lines(gantry_run["out"])
    assert any(line.startswith("gantry skew y1 - y2 (sync cross_coupling): rms") for line in ran)
    assert _figure_lines(out) == ran
    entities = _entities(gantry_run["rrd"])
    assert {"/axes/gantry/skew_um", "/axes/y1/tracking/z1_um", "/axes/y2/tracking/z1_um"} <= entities


def test_the_recordings_layout_has_the_xy_path_in_a_2d_view_and_each_axis(xy_run):
    from motor_twin.telemetry.blueprint import views_in_file

    views = views_in_file(xy_run["rrd"])
    kinds = {name: kind for kind, name in views}
    path_view = next(name for name in kinds if name.startswith("XY path [mm]"))
    assert kinds[path_view] == "2D"                   # a spatial view: equal scales, a circle stays round
    assert any(name.startswith("contour error [um]") for name in kinds)
    assert any(name.startswith("x: z1 [um]") for name in kinds) and any(name.startswith("y: z1 [um]") for name in kinds)


def test_the_html_report_of_an_xy_recording_has_the_path_the_contour_error_and_a_section_per_axis(xy_run):
    page = xy_run["dir"] / "xy.html"
    code, out, err = _run(["report", str(xy_run["rrd"]), "-o", str(page)])
    assert code == 0, err
    html = page.read_text()
    assert "<h2>Axis x (diarc), node 1</h2>" in html and "<h2>Axis y (diarc), node 2</h2>" in html
    assert "<h2>What the axes do together</h2>" in html
    assert 'aria-label="XY path: desired (dashed), measured x, y"' in html
    contour = next(line for line in _figure_lines(xy_run["out"]) if line.startswith("contour error"))
    assert contour in html                                 # the run's own line, same digits
    assert html.index("Axis x (diarc)") < html.index("Axis y (diarc)")


def test_the_html_report_of_a_gantry_recording_shows_the_skew(gantry_run):
    page = gantry_run["dir"] / "g.html"
    code, out, err = _run(["report", str(gantry_run["rrd"]), "-o", str(page)])
    assert code == 0, err
    html = page.read_text()
    assert 'aria-label="gantry skew y1 - y2 [um] (sync cross_coupling)' in html
    assert all(f"<h2>Axis {a} (diarc), node {n}</h2>" in html for a, n in (("x", 1), ("y1", 2), ("y2", 3)))


def test_health_keeps_one_record_per_axis_each_in_its_own_history(xy_run):
    assert f"health records appended to {xy_run['store']}: axis x diarc #1, axis y diarc #1" in xy_run["out"]
    code, out, err = _run(["health", str(xy_run["store"]), "--json", str(xy_run["dir"] / "h.json")])
    assert code == 0, err
    assert "axis x  controller diarc  sessions 1" in out and "axis y  controller diarc  sessions 1" in out
    from motor_twin.health.store import HealthStore

    with HealthStore.create_or_open(str(xy_run["store"])) as store:
        axes = sorted(store._db.execute("SELECT axis, axis_name FROM records").fetchall())
    assert [tuple(a) for a in axes] == [("x", "x (node 1)"), ("y", "y (node 2)")]


def test_health_axis_names_the_stage_before_each_axis(tmp_path):
    store = tmp_path / "h.db"
    code, out, err = _run(["run", str(CONFIGS / "xy.yaml"), "--in-process", "--set", "duration_s=0.05",
                           "--set", "health.axis=stage7", "--health", str(store)])
    assert code == 0, err
    assert "axis stage7/x diarc #1, axis stage7/y diarc #1" in out


def test_compare_of_a_multi_axis_session_over_the_bus_records_each_controllers_axes_and_health(tmp_path):
    """One recording, each controller's axes under their own tree (``diarc/axes/x``) with its
    path and contour error beside them; ``inspect`` prints the figures compare printed; one
    health record per axis and controller."""
    rrd, store = tmp_path / "c.rrd", tmp_path / "h.db"
    code, out, err = _run(["compare", str(CONFIGS / "xy.yaml"), "--controllers", "diarc,iarc",
                           "--set", "duration_s=0.3", "--rerun", f"save={rrd}", "--health", str(store)])
    assert code == 0, err
    entities = _entities(rrd)
    for kind in ("diarc", "iarc"):
        assert {f"/{kind}/axes/x/tracking/z1_um", f"/{kind}/axes/y/tracking/z1_um", f"/{kind}/axes/info",
                f"/{kind}/axes/xy/actual_mm", f"/{kind}/axes/xy/contour_error_um"} <= entities
    printed = [line for line in out.splitlines()
               if line.startswith(("x (", "y (", "diarc: contour", "iarc: contour"))]
    assert len(printed) == 4 + 4 + 2       # a row and an estimates line per axis and controller, 2 contour lines
    code, again, err = _run(["inspect", str(rrd)])
    assert code == 0, err
    assert [line for line in again.splitlines()
            if line.startswith(("x (", "y (", "diarc: contour", "iarc: contour")) and "cycles at" not in line] == printed
    assert "axis x diarc #1, axis y diarc #1" in out and "axis x iarc #1, axis y iarc #1" in out
    from motor_twin.telemetry.blueprint import views_in_file

    paths = [kind for kind, name in views_in_file(rrd) if name.startswith("XY path [mm]")]
    # each controller's tab has its XY path: two in every layout sent (at the start, at the end)
    assert paths and set(paths) == {"2D"} and len(paths) % 2 == 0
    html = tmp_path / "c.html"
    code, _, err = _run(["report", str(rrd), "-o", str(html)])
    assert code == 0, err
    page = html.read_text()
    for kind in ("diarc", "iarc"):                    # each controller's path, contour line and axes
        assert f"{kind}: What the axes do together" in page and f"{kind}: contour error" in page
        assert f"Axis x ({kind}), node 1" in page and f"Axis y ({kind}), node 2" in page
    # each axis stands against its own history, kept by name though a drive identity answered
    assert page.count("axis x, session 1 of 1") == 2 and page.count("axis y, session 1 of 1") == 2
    assert "no record of this run" not in page
    from motor_twin.health.store import HealthStore

    with HealthStore.create_or_open(str(store)) as db:
        rows = sorted(tuple(r) for r in db._db.execute("SELECT axis, controller FROM records").fetchall())
    assert rows == [("x", "diarc"), ("x", "iarc"), ("y", "diarc"), ("y", "iarc")]


def test_a_multi_axis_run_over_the_bus_records_each_node_and_reads_back_the_same(tmp_path):
    rrd, store, html = tmp_path / "bus.rrd", tmp_path / "h.db", tmp_path / "bus.html"
    code, out, err = _run(["run", str(CONFIGS / "xy.yaml"), "--set", "duration_s=0.2", "--rerun", f"save={rrd}",
                           "--health", str(store)])
    assert code == 0, err
    code, _, err = _run(["report", str(rrd), "-o", str(html)])
    assert code == 0, err
    page = html.read_text()
    assert "axis x, session 1 of 1" in page and "axis y, session 1 of 1" in page, "each axis against its history"
    entities = _entities(rrd)
    assert {"/axes/x/loop/bus_load_pct", "/axes/y/loop/bus_load_pct", "/axes/xy/contour_error_um"} <= entities
    code, back, err = _run(["inspect", str(rrd)])
    assert code == 0, err
    assert _figure_lines(back) == _figure_lines(out) and any(line.startswith("contour error") for line in back.splitlines())


class _Grab:
    """An observer that keeps each axis's recorder, as the Rerun streamer reads it."""

    def __init__(self, seen):
        self.seen = seen

    def start(self, recorder, info):
        self.seen[info["label"]] = recorder

    def stop(self):
        pass


def test_the_loop_holds_the_xy_point_and_contour_error_of_every_cycle_while_it_runs():
    """What a live viewer is sent mid-run: the cycles so far, the figures the run ends with."""
    import numpy as np

    from motor_twin.config import load_session
    from motor_twin.runtime.axes import run_axes

    seen, mid = {}, {}

    def at_cycle_300():
        rec = seen["x"]
        if rec.count == 300:
            mid["err"] = np.array(rec.view("xy_contour_error_m", 0, 300))
            mid["xy"] = np.array([rec.view("xy_x_m", 0, 300), rec.view("xy_y_m", 0, 300)]).T

    result = run_axes(load_session(CONFIGS / "xy.yaml", ["duration_s=0.5"]), observers=[[_Grab(seen)], [_Grab(seen)]],
                      before_cycle=at_cycle_300)
    assert mid, "the hook did not see cycle 300"
    assert np.array_equal(mid["err"], result.contour_error_m[:300]) and mid["err"].max() > 0
    assert np.array_equal(mid["xy"], result.measured_m[:300])
    e = result.contour_error_m
    assert result.report["contour"]["rms_m"] == pytest.approx(float(np.sqrt(np.mean(e * e))), rel=1e-12)


def test_the_loop_holds_the_gantry_skew_of_every_cycle_beside_y1s_signals():
    """The skew the streamer sends with Y1's batches: y1 - y2 measured, every cycle."""
    import numpy as np

    from motor_twin.config import load_session
    from motor_twin.runtime.axes import run_axes

    seen = {}
    result = run_axes(load_session(CONFIGS / "gantry.yaml", ["duration_s=0.3"]),
                      observers=[[_Grab(seen)] for _ in range(3)])
    rec = seen["y1"]
    skew = np.array(rec.view("gantry_skew_m", 0, rec.count))
    j1, j2 = result.names.index("y1"), result.names.index("y2")
    assert len(skew) == len(result.times_s)
    assert np.array_equal(skew, result.measured_m[:, j1] - result.measured_m[:, j2]) and np.abs(skew).max() > 0


def test_the_xy_path_and_contour_error_reach_the_recording_through_the_streamer_not_at_the_end(tmp_path):
    """The run's streamers send the trail and the contour error with their batches: a
    recording that only had the start (description, desired path) and the streams holds them."""
    import numpy as np

    from motor_twin.config import load_session, parse_rerun_modes
    from motor_twin.runtime.axes import run_axes
    from motor_twin.telemetry.axes_recording import read_axes
    from motor_twin.telemetry.axes_view import TogetherSender, log_axes_start
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    session = load_session(CONFIGS / "xy.yaml", ["duration_s=0.3"])
    rrd = tmp_path / "live.rrd"
    tel = RerunTelemetry(parse_rerun_modes(f"save={rrd}", "--rerun"), ["axes/x", "axes/y"])
    log_axes_start(tel.rec, session, ["x", "y"], ["diarc", "diarc"])
    together = TogetherSender()
    try:
        result = run_axes(session, observers=[[tel.streamer(label="axes/x", together=together)],
                                              [tel.streamer(label="axes/y", together=together)]])
    finally:
        tel.close()
    axes = read_axes(rrd)
    assert axes is not None and axes.desired_mm is not None and len(axes.desired_mm) > 100
    assert np.allclose(axes.contour_error_m, result.contour_error_m, rtol=1e-12, atol=1e-15)
    assert np.allclose(axes.actual_mm, result.measured_m * 1e3, rtol=1e-6, atol=1e-6)   # 2-D points: float32
    assert axes.summary()["contour"]["rms_m"] == pytest.approx(result.report["contour"]["rms_m"], rel=1e-9)
