"""The default blueprint serializes, loads back with Rerun's reader, and has the views we promise."""

from motor_twin.telemetry.blueprint import default_blueprint, views_in_file
from rerun_helpers import record, short_session

PARAMS = ["mass", "viscous", "coulomb", "offset"]


def test_saved_blueprint_loads_and_lists_its_views(tmp_path):
    path = tmp_path / "layout.rbl"
    default_blueprint(["diarc", "iarc"], PARAMS).save("motor_twin", str(path))
    views = views_in_file(path)
    names = [name for _, name in views]
    for expected in ["position [m]", "tracking error z1 [um]", "force [N]: command, applied",
                     "dc_hat [N]", "prediction error eps [N]", "covariance", "excitation",
                     "loop health: compute time [us] and drive channels",
                     "persistent excitation (47): condition number per cycle and move"]:
        assert expected in names
    # one plot per parameter (the reader returns views in storage order, not layout order)
    assert sorted(n for n in names if n.endswith("estimate, truth, bounds")) == \
        sorted(f"{p}: estimate, truth, bounds" for p in PARAMS)
    kinds = {k for k, _ in views}
    assert {"TimeSeries", "TextLog", "TextDocument"} <= kinds
    assert len(views) == 9 + len(PARAMS) + 3


def test_a_saved_session_carries_the_blueprint(tmp_path):
    path = tmp_path / "run.rrd"
    record(path, short_session("duration_s=0.2"))
    assert "tracking error z1 [um]" in [name for _, name in views_in_file(path)]
