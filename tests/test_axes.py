"""Sessions with several axes: the config (one clear line for each bad entry), each axis as a
one-axis session, the XY path's contour error, the gantry's skew with and without its
synchronising term, the lockstep loop over a list of drives, and one-axis sessions as before."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from drivers.base import Drive, DriveFault
from drivers.direct import DirectDrive
from motor_twin.cli import main
from motor_twin.config import ConfigError, axis_sessions, load_session, session_to_data
from motor_twin.control.path import XYPathCurve
from motor_twin.control.trajectory import default_trajectory
from motor_twin.plant.coupling import BeamCoupling
from motor_twin.runtime.axes import run_axes
from motor_twin.runtime.drives import build_plant

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
TWO_AXES = {"axes": [{"name": "x", "drive": {"node_id": 1}}, {"name": "y", "drive": {"node_id": 2}}]}
# the gantry's skew bound with the synchronising term on configs/gantry.yaml (docs/axes.md)
GANTRY_SKEW_BOUND_M = 300e-6


def _write(tmp_path, data) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# ---------------------------------------------------------------- config


@pytest.mark.parametrize("data, fragment", [
    ({"axes": []}, "axes: expected a list of at least one axis"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}}, {"name": "y", "drive": {"node_id": 1}}]},
     "axes[1].drive.node_id: 1 is also axis x's; each axis its own node id"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}}, {"name": "x", "drive": {"node_id": 2}}]},
     "axes[1].name: x is also axes[0]'s name"),
    ({**TWO_AXES, "path": {"axes": ["x", "z"]}}, "path.axes: 'z' is not an axis of the session; its axes: x, y"),
    ({"path": {"axes": ["x", "y"]}}, "path: needs axes:"),
    ({"gantry": {"axes": ["y1", "y2"]}}, "gantry: needs axes:"),
    ({**TWO_AXES, "path": {"axes": ["x", "x"]}}, "path.axes: name two different axes"),
    ({**TWO_AXES, "path": {"axes": ["x", "y"], "center_m": [0.0, 0.0]}},
     "path.center_m: the circle starts at (0, -0.05) m, but the axes start at rest at (0, 0)"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}, "trajectory": {"kind": "sine"}},
               {"name": "y", "drive": {"node_id": 2}}], "path": {"axes": ["x", "y"]}},
     "axes[0].trajectory: axis x follows path (an XY path); drop its own trajectory"),
    ({**TWO_AXES, "path": {"axes": ["x", "y"]}, "gantry": {"axes": ["x", "y"]}},
     "gantry.axes: axis x is in path already"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}, "motr": {}}]}, "axes[0].motr: unknown key; allowed here: name, motor"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}, "motor": {"mass": -2}}]},
     "axes[0].motor.mass: -2 is out of range"),
    ({"axes": [{"name": "1x", "drive": {"node_id": 1}}]}, "axes[0].name: '1x': a short identifier"),
    ({"axes": [{"name": "x", "drive": {"node_id": 1}, "motor": {"mass": 9.0}}]},
     "axes[0] (x): controller.bounds.mass: [1.25, 4.25] does not contain the nominal motor.mass 9"),
    ({**TWO_AXES, "axes_stop": "some"}, "axes_stop: 'some' is not allowed; choose one of all, own"),
])
def test_a_bad_multi_axis_session_is_one_line_naming_the_key(tmp_path, capsys, data, fragment):
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_session(path)
    assert fragment in str(err.value) and "\n" not in str(err.value)
    assert main(["run", str(path), "--in-process"]) == 2
    out = capsys.readouterr()
    assert out.err.startswith("motor-twin: error: ") and len(out.err.strip().splitlines()) == 1
    assert "Traceback" not in out.err and fragment in out.err


def test_each_axis_is_a_one_axis_session_with_its_own_keys_merged_over_the_shared_ones():
    session = load_session(CONFIGS / "xy.yaml")
    x, y = axis_sessions(session)
    assert (x.drive.node_id, y.drive.node_id) == (1, 2)
    assert (x.motor.mass, y.motor.mass) == (2.75, 3.25)           # y's own mass; the rest shared
    assert x.motor.viscous == y.motor.viscous == session.motor.viscous
    assert x.controller.k1 == y.controller.k1 == 150.0
    assert x.rate_hz == y.rate_hz == 1000.0
    assert len({x.seed, y.seed, session.seed}) == 3                 # a seed of each axis's own
    assert not x.axes and x.path is None and x.gantry is None       # ordinary one-axis sessions
    # each axis follows its coordinate of the circle: x from 0 to +r and back, y from 0 to 2r
    tx, ty = default_trajectory(x), default_trajectory(y)
    ts = np.linspace(0.0, tx.duration_s, 4001)
    xs, ys = np.array([tx.at(t)[0] for t in ts]), np.array([ty.at(t)[0] for t in ts])
    assert xs.max() == pytest.approx(0.05, abs=1e-6) and xs.min() == pytest.approx(-0.05, abs=1e-6)
    assert ys.max() == pytest.approx(0.10, abs=1e-6) and abs(xs[-1]) < 1e-12 and abs(ys[-1]) < 1e-12


def test_a_one_axis_session_is_its_own_only_axis_and_stores_as_before(default_session):
    assert axis_sessions(default_session) == [default_session]
    data = session_to_data(default_session)
    assert not {"axes", "path", "gantry", "axes_stop"} & set(data)     # a recording reads as before
    assert not {"path", "path_coordinate"} & set(data["trajectory"])


@pytest.mark.parametrize("name", ["xy", "gantry"])
def test_a_multi_axis_session_reads_back_equal_from_its_stored_data(name):
    from motor_twin.config import session_from_record

    session = load_session(CONFIGS / f"{name}.yaml")
    assert session_from_record(json.loads(json.dumps(session_to_data(session)))) == session
    assert load_session(None, []) == session_from_record(session_to_data(load_session(None)))


def test_one_axis_following_a_path_coordinate_is_checked_as_the_path_is():
    with pytest.raises(ConfigError, match="trajectory.path: required when trajectory.kind is path"):
        load_session(None, ["trajectory.kind=path"])
    with pytest.raises(ConfigError, match="trajectory.path.center_m: the circle starts at"):
        load_session(None, ["trajectory.kind=path", "trajectory.path={kind: circle, center_m: [1, 1]}"])
    one = load_session(None, ["trajectory.kind=path", "trajectory.path={kind: circle}", "trajectory.path_coordinate=1"])
    assert default_trajectory(one).at(10.0)[0] == pytest.approx(0.0, abs=1e-12)     # round and back to rest


def test_the_gantry_second_axis_follows_the_first_ones_trajectory():
    session = load_session(CONFIGS / "gantry.yaml")
    x, y1, y2 = axis_sessions(session)
    assert y1.trajectory == y2.trajectory != x.trajectory
    assert y2.motor.mass == pytest.approx(1.2 * y1.motor.mass)


# ---------------------------------------------------------------- the contour error


def _path(**keys):
    return load_session(None, [f"{k}={v}" for k, v in {
        "axes": "[{name: x, drive: {node_id: 1}}, {name: y, drive: {node_id: 2}}]", **keys}.items()]).path


def test_the_contour_error_of_a_point_off_a_circle_is_its_distance_to_the_circle():
    curve = XYPathCurve(_path(**{"path": "{axes: [x, y], kind: circle}"}))    # centre (0, 0.05), r 0.05
    angles = np.linspace(0.0, 2 * np.pi, 9)
    off = np.array([3e-6, -7e-6, 1e-5, 0.0, 2e-6, -1e-6, 4e-6, 5e-6, -2e-5])
    x, y = (0.05 + off) * np.cos(angles), 0.05 + (0.05 + off) * np.sin(angles)
    err = curve.contour_error(np.zeros(9), x, y)
    assert err == pytest.approx(np.abs(off), abs=1e-12)
    # the point on the circle but a quarter turn behind is on the path: no per-axis error counts
    assert curve.contour_error(np.array([0.5]), np.array([0.05]), np.array([0.05]))[0] < 1e-12


def test_the_contour_error_off_a_line_and_a_figure_eight_is_the_normal_distance():
    line = XYPathCurve(_path(**{"path": "{axes: [x, y], kind: line, end_m: [0.3, 0.4]}"}))
    t = np.array([0.3, 0.6, 1.0])
    s = np.array([line.phase.at(v)[0] for v in t])                # along the line, m
    normal = np.array([-0.8, 0.6])
    d = np.array([5e-6, -3e-6, 1e-5])
    pts = s[:, None] * np.array([0.6, 0.8]) + d[:, None] * normal
    assert line.contour_error(t, pts[:, 0], pts[:, 1]) == pytest.approx(np.abs(d), abs=1e-10)
    eight = XYPathCurve(_path(**{"path": "{axes: [x, y], kind: figure_eight, size_m: 0.05}"}))
    t = np.array([0.5, 1.0, 1.5])
    p = np.array([eight.phase.at(v)[0] for v in t])
    tangent = np.stack([0.05 * np.cos(p), 0.05 * np.cos(2 * p)], axis=-1)
    n = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1) / np.linalg.norm(tangent, axis=1)[:, None]
    on = np.stack([0.05 * np.sin(p), 0.025 * np.sin(2 * p)], axis=-1)
    pts = on + 4e-6 * n
    assert eight.contour_error(t, pts[:, 0], pts[:, 1]) == pytest.approx([4e-6] * 3, rel=1e-3)


def test_a_csv_path_is_followed_and_its_start_checked(tmp_path):
    ts = np.arange(0.0, 1.0001, 0.01)
    shape = 0.5 - 0.5 * np.cos(np.pi * ts)                      # from rest to rest
    rows = "t_s,x_m,y_m\n" + "".join(f"{t:.2f},{0.02 * s:.9f},{0.01 * s:.9f}\n" for t, s in zip(ts, shape))
    (tmp_path / "p.csv").write_text(rows)
    data = {**TWO_AXES, "path": {"axes": ["x", "y"], "kind": "csv", "file": "p.csv"}}
    session = load_session(_write(tmp_path, data))
    x, y = (default_trajectory(s) for s in axis_sessions(session))
    assert x.at(1.0)[0] == pytest.approx(0.02) and y.at(0.5)[0] == pytest.approx(0.005, abs=1e-6)
    (tmp_path / "p.csv").write_text(rows.replace("0.00,0.000000000,0.000000000", "0.00,0.001,0.0"))
    assert main(["run", str(tmp_path / "s.yaml"), "--in-process"]) == 2


# ---------------------------------------------------------------- runs


def test_the_xy_stage_tracks_a_circle_with_a_small_contour_error_and_reports_it(tmp_path, capsys):
    # a quarter of the circle is enough to see the figures
    out = tmp_path / "r.json"
    assert main(["run", str(CONFIGS / "xy.yaml"), "--in-process", "--set", "duration_s=0.45",
                 "--report", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[2].startswith("x (diarc)") and text.splitlines()[3].startswith("y (diarc)")
    assert "contour error (x, y on the circle, radial (exact)): rms" in text
    report = json.loads(out.read_text())
    assert set(report["axes"]) == {"x", "y"} and report["axes"]["y"]["node_id"] == 2
    c = report["contour"]
    assert 0.0 < c["rms_m"] < 20e-6 and c["max_m"] < 60e-6
    # the contour error is not the per-axis errors: each axis's own error is larger than it at times
    assert c["rms_m"] <= max(report["axes"][a]["metrics"]["e_rms_m"] for a in "xy") * 2


def test_check_counts_every_axiss_node_in_the_bus_budget_as_the_run_does(capsys):
    assert main(["check", str(CONFIGS / "xy.yaml")]) == 0
    out = capsys.readouterr().out
    for frame in ("RPDO1 0x201", "TPDO1 0x181", "RPDO1 0x202", "TPDO1 0x182"):
        assert frame in out
    assert main(["check", str(CONFIGS / "xy.yaml"), "--set", "rate_hz=2000"]) == 2
    err = capsys.readouterr().err.strip()
    assert "of 2 nodes" in err and len(err.splitlines()) == 1


def test_over_the_bus_the_run_prints_the_shared_bus_and_each_nodes_share(capsys):
    """The gantry preset as shipped runs over the bus (its three nodes need CAN FD at 1 kHz),
    and the terminal shows the one bus's load and what each node put on it."""
    assert main(["run", str(CONFIGS / "gantry.yaml"), "--set", "duration_s=0.1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    bus = [i for i, line in enumerate(lines) if line.startswith("bus ")]
    assert len(bus) == 1 and "3 nodes: load" in lines[bus[0]] and "CAN FD" in lines[bus[0]]
    total = float(lines[bus[0]].split("load ")[1].split(" %")[0])
    nodes = lines[bus[0] + 1:bus[0] + 4]
    assert [line.split()[0:3] for line in nodes] == [["node", "1", "(x):"], ["node", "2", "(y1):"],
                                                     ["node", "3", "(y2):"]]
    shares = [float(line.split(":")[1].split(" %")[0]) for line in nodes]
    assert all(share > 0 for share in shares) and abs(sum(shares) - total) < 0.2


def test_compare_runs_the_whole_stage_under_each_controller(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main(["compare", str(CONFIGS / "xy.yaml"), "--in-process", "--controllers", "diarc,pid",
                 "--set", "duration_s=0.3", "--report", str(out)]) == 0
    text = capsys.readouterr().out
    assert [line.split()[0:2] for line in text.splitlines()[2:6]] == [["x", "(diarc)"], ["y", "(diarc)"],
                                                                      ["x", "(pid)"], ["y", "(pid)"]]
    runs = json.loads(out.read_text())["runs"]
    assert [r["controller"] for r in runs] == ["diarc", "pid"]
    assert runs[0]["axes"]["x"]["controller"] == "diarc" and runs[1]["axes"]["y"]["controller"] == "pid"
    assert "diarc: contour error" in text and "pid: contour error" in text
    assert runs[0]["contour"]["rms_m"] < runs[1]["contour"]["rms_m"]      # DIARC holds the circle closer


def test_compare_of_a_multi_axis_session_runs_every_controller_over_the_bus(tmp_path, capsys):
    out = tmp_path / "bus.json"
    assert main(["compare", str(CONFIGS / "xy.yaml"), "--controllers", "diarc,pid",
                 "--set", "duration_s=0.3", "--report", str(out)]) == 0
    text = capsys.readouterr().out
    assert [line.split()[0:2] for line in text.splitlines()[2:6]] == [["x", "(diarc)"], ["y", "(diarc)"],
                                                                      ["x", "(pid)"], ["y", "(pid)"]]
    assert "diarc: bus virtual" in text and "pid: bus virtual" in text      # each controller's bus line
    runs = json.loads(out.read_text())["runs"]
    assert [r["controller"] for r in runs] == ["diarc", "pid"]
    for run in runs:                          # every axis went through its own node on the bus
        assert [run["axes"][n]["drive"]["node_id"] for n in ("x", "y")] == [1, 2]
        assert run["axes"]["x"]["drive"]["frames"]["sync"] > 0
    # lockstep over the bus: each controller's circle as that controller's run alone gives it
    alone = run_axes(load_session(CONFIGS / "xy.yaml", ["duration_s=0.3"]), "pid").report["contour"]
    assert abs(runs[1]["contour"]["rms_m"] - alone["rms_m"]) < 0.05 * alone["rms_m"]
    assert runs[0]["contour"]["rms_m"] < runs[1]["contour"]["rms_m"]


def test_a_sweep_over_a_multi_axis_session_is_refused_in_one_line(tmp_path):
    from motor_twin.sweep.spec import SweepError, load_sweep

    path = tmp_path / "s.yaml"
    path.write_text(f"base: {CONFIGS / 'xy.yaml'}\naxes:\n  motor.mass: [2.0, 3.0]\n")
    with pytest.raises(SweepError, match="a session with several axes .axes. is not swept yet"):
        load_sweep(path)


def _gantry_skew(*sets: str) -> dict:
    session = load_session(CONFIGS / "gantry.yaml", list(sets))
    return run_axes(session).report["gantry"]


@pytest.mark.parametrize("sync", [
    ["gantry.sync=cross_coupling"],
    # the difference loop is the skew's only damping there: its kd is larger (docs/axes.md)
    ["gantry.sync=mean_difference", "gantry.sync_kp_N_per_m=2e5", "gantry.sync_kd_N_s_per_m=600"],
], ids=["cross_coupling", "mean_difference"])
def test_the_gantry_synchronising_term_holds_the_skew_within_its_bound_and_without_it_not(sync):
    held = _gantry_skew(*sync)
    free = _gantry_skew("gantry.sync=none")
    assert held["sync"] == sync[0].split("=")[1] and free["sync"] == "none"
    assert held["max_m"] <= GANTRY_SKEW_BOUND_M < free["max_m"]
    assert held["rms_m"] < 0.7 * free["rms_m"]


def test_the_beam_pulls_the_two_plants_together_with_equal_and_opposite_forces():
    session = load_session(CONFIGS / "gantry.yaml", ["gantry.racking={kind: constant, value: 0.0}"])
    _, y1, y2 = axis_sessions(session)
    a, b = build_plant(y1), build_plant(y2)
    a.position_m, b.position_m = 1e-4, -1e-4
    beam = BeamCoupling(session.gantry, 0, 1)
    beam.before_step([a, b])
    k = session.gantry.beam_stiffness_N_per_m
    assert a.external_force_N == pytest.approx(-k * 2e-4) and b.external_force_N == -a.external_force_N
    v_before = a.velocity_m_s
    a.advance(0.0, 1e-3)
    lone = build_plant(y1)
    lone.position_m = 1e-4
    lone.advance(0.0, 1e-3)
    assert a.velocity_m_s < lone.velocity_m_s and v_before == 0.0    # pulled back toward the other


class _FaultingDrive(Drive):
    """An in-process axis whose drive faults at a given cycle."""

    def __init__(self, inner: DirectDrive, at_s: float):
        self.inner, self.at_s = inner, at_s
        self.command_interface = inner.command_interface
        self.disabled = False

    def read(self, t_s):
        if t_s >= self.at_s:
            raise DriveFault("following error")
        return self.inner.read(t_s)

    def write(self, command, demand_m=None):
        self.inner.write(command, demand_m)

    def disable(self):
        self.disabled = True


def _faulting_pair(stop: str):
    session = load_session(CONFIGS / "xy.yaml", ["duration_s=0.2", f"axes_stop={stop}"])
    x, y = axis_sessions(session)
    dx, dy = DirectDrive(build_plant(x), x.period_s), DirectDrive(build_plant(y), y.period_s)
    return session, dx, _FaultingDrive(dy, 0.1)


def test_a_fault_on_one_axis_stops_all_of_them_by_default_and_the_error_names_it():
    session, dx, dy = _faulting_pair("all")
    with pytest.raises(DriveFault, match="axis y: following error") as err:
        run_axes(session, drives=[dx, dy], probes=[dx, None])
    assert dy.disabled and dx._target == 0.0                   # both left safe
    assert err.value.result.report["axes"]["x"]["loop"]["cycles"] == 100


def test_axes_stop_own_keeps_the_other_axes_running():
    session, dx, dy = _faulting_pair("own")
    report = run_axes(session, drives=[dx, dy], probes=[dx, None]).report
    assert report["ended"] == "completed" and report["axes"]["x"]["ended"] == "completed"
    assert report["axes"]["y"]["ended"] == "stopped: following error" and dy.disabled
    assert report["axes"]["x"]["loop"]["cycles"] == 200


def test_the_loop_reads_every_drive_then_writes_every_drive_each_cycle():
    calls = []

    class Logged(DirectDrive):
        def read(self, t_s):
            calls.append(("read", self.name_of, round(t_s * 1000)))
            return super().read(t_s)

        def write(self, command, demand_m=None):
            calls.append(("write", self.name_of, None))
            super().write(command, demand_m)

    session = load_session(CONFIGS / "xy.yaml", ["duration_s=0.002"])
    drives = []
    for name, one in zip("xy", axis_sessions(session)):
        d = Logged(build_plant(one), one.period_s)
        d.name_of = name
        drives.append(d)
    run_axes(session, drives=drives, probes=drives)
    assert calls == [("read", "x", 0), ("read", "y", 0), ("write", "x", None), ("write", "y", None),
                     ("read", "x", 1), ("read", "y", 1), ("write", "x", None), ("write", "y", None)]


def test_the_path_start_is_smooth_its_accelerations_bounded():
    session = load_session(CONFIGS / "xy.yaml")
    for one in axis_sessions(session):
        tr = default_trajectory(one)
        samples = [tr.at(t) for t in np.linspace(0.0, tr.duration_s, 2000)]
        assert samples[0] == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-15)
        assert max(abs(s[2]) for s in samples) < 2.0                 # m/s^2: 0.8 centripetal + the ramp
        assert all(math.isfinite(s[3]) for s in samples)


def test_a_multi_axis_run_that_missed_cycles_warns_naming_every_axis(capsys):
    """One clock paces every axis: a realtime run that missed more than 1 % of its cycles says
    so once, naming all of them (the report's clock figures, whatever machine made them)."""
    from motor_twin.cli.axes_run import print_axes

    report = run_axes(load_session(CONFIGS / "xy.yaml", ["duration_s=0.05"])).report
    report["clock"] = {"method": "hybrid", "cycles": 50, "missed": 10, "late_p50_us": 1.0, "late_p99_us": 300.0,
                       "late_max_us": 900.0, "late_over_100us": 4, "spin_us": 150.0}
    print_axes(report)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("motor-twin: warning: x (diarc), y (diarc): 10 of 60 cycles missed")
    report["clock"]["missed"] = 0
    print_axes(report)
    assert capsys.readouterr().err == ""
