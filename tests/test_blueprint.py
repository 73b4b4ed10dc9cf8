"""The default blueprint serializes, loads back with Rerun's reader, and has the views we promise."""

import rerun.blueprint as rrb

from motor_twin.telemetry.blueprint import default_blueprint, views_in_file
from rerun_helpers import record, short_session

PARAMS = ["mass", "viscous", "coulomb", "offset"]
Z1 = "{}: z1 [um]; +-1 count grey, +-e_F red, e_M o, faults x"


def _tabs(bp):
    return {tab.name: tab for tab in bp.root_container.contents}


def _views(node):
    if isinstance(node, rrb.containers.Container):
        for child in node.contents:
            yield from _views(child)
    else:
        yield node


def test_saved_blueprint_loads_and_lists_its_views(tmp_path):
    path = tmp_path / "layout.rbl"
    default_blueprint(["diarc", "pid"], PARAMS).save("motor_twin", str(path))
    names = [name for _, name in views_in_file(path)]
    # one z1 plot per run, with its unit, band and e_F: PID's tens of um do not flatten DIARC's
    assert names.count(Z1.format("diarc")) == 2    # overview and live
    assert names.count(Z1.format("pid")) == 2
    # loop health split by unit: no plot mixes %, us and counts
    for title in ["control step [us] (diarc blue, pid orange)", "bus load [%]",
                  "lateness [us] (realtime clock only)", "missed cycles [count] (realtime clock only)"]:
        assert title in names
    for p in PARAMS:
        assert f"{p}: estimate error [% of truth]" in names           # in the estimates tab
    for p, unit in [("mass", "kg"), ("viscous", "N*s/m"), ("coulomb", "N"), ("offset", "N")]:
        assert f"{p} [{unit}]: estimate, truth (white), bounds (grey)" in names
    assert "results" in names and "diarc: session" in names
    assert "persistent excitation (47): condition number per cycle and move [-]" in names
    kinds = {k for k, _ in views_in_file(path)}
    assert {"TimeSeries", "TextLog", "TextDocument"} <= kinds


def test_the_overview_opens_first_on_the_whole_run_and_the_live_tab_scrolls():
    bp = default_blueprint(["diarc"], PARAMS)
    tabs = list(_tabs(bp))
    assert tabs[0] == "overview" and bp.root_container.active_tab == 0
    overview, live = (list(_views(_tabs(bp)[name])) for name in tabs[:2])
    assert tabs[1].startswith("live")
    # no visible time range: the whole recording (a live one grows); live: a window ending at the cursor
    assert overview and not any("VisibleTimeRanges" in v.properties for v in overview)
    assert live and all("VisibleTimeRanges" in v.properties for v in live)


def test_every_plot_title_carries_a_unit_or_says_what_it_counts():
    bp = default_blueprint(["diarc", "iarc"], PARAMS)
    for view in _views(bp.root_container):
        if isinstance(view, rrb.TimeSeriesView):
            assert "[" in view.name or "(0/1)" in view.name or "Gamma" in view.name, view.name


def test_a_controller_without_estimates_gets_no_estimate_views():
    names = [v.name for v in _views(default_blueprint(["pid"], []).root_container)]
    assert not any("estimate" in n for n in names)
    assert Z1.format("pid") in names


def test_a_saved_session_carries_the_blueprint(tmp_path):
    path = tmp_path / "run.rrd"
    record(path, short_session("duration_s=0.2"))
    assert Z1.format("diarc") in [name for _, name in views_in_file(path)]


def test_a_z1_axis_the_viewer_would_label_only_at_zero_gets_a_range_the_others_fit_themselves():
    from motor_twin.telemetry.blueprint import z1_range_um

    assert z1_range_um(74.0) == (-100.0, 100.0)     # PID: lines every 10 um too dense, every 100 only "0"
    assert z1_range_um(8.0) == (-10.0, 10.0)
    assert z1_range_um(14.0) is None and z1_range_um(2.5) is None and z1_range_um(0.0) is None
