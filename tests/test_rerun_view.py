"""What the viewer is given to draw: events at the time they happened, estimate errors in %,
the +-1 count band, e_F and e_M marks, the results table and the readable session text."""

import csv
from pathlib import Path

import numpy as np
import pytest

from motor_twin.config import load_session, parse_rerun_modes
from motor_twin.runtime.session import run_session
from motor_twin.telemetry import schema
from motor_twin.telemetry.recording import _read_chunks, _scalars
from rerun_helpers import record, short_session


class SkippingClock:
    """Lockstep, except that cycles 100-149 are missed (as a realtime clock skips them), and
    an EMCY-like event is raised by 'the drive' while cycle 200 runs."""

    def attach_recorder(self, recorder):
        self.rec = recorder

    def start(self, period_s, cycles):
        pass

    def wait(self, k):
        if k == 100:
            k = 150
        if k == 200:
            self.rec.event("ERROR", "EMCY 0x8611 from node 1 at t = 0.1000 s: following error")
        return k

    def stats(self):
        return {}


def _time_of(batches, timeline=schema.TIMELINE):
    return np.concatenate([b.column(timeline).to_numpy() for b in batches if timeline in b.schema.names])


def test_an_event_after_missed_cycles_is_shown_at_the_time_in_its_own_text(tmp_path):
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    session = load_session(None, ["duration_s=0.2", "drive.watchdog_cycles=100"])
    path = tmp_path / "skip.rrd"
    tel = RerunTelemetry(parse_rerun_modes([f"save={path}"]), ["diarc"])
    try:
        run_session(session, observers=[tel.streamer()], clock=SkippingClock())
    finally:
        tel.close()
    ent = _read_chunks(Path(path))
    events = [b for b in ent["/diarc/" + schema.EVENTS] if "TextLog:text" in b.schema.names]
    texts = [t[0] for b in events for t in b.column("TextLog:text").to_pylist()]
    times_s = _time_of(events).astype("timedelta64[ns]").astype(np.int64) * 1e-9
    i = next(i for i, t in enumerate(texts) if "EMCY" in t)
    assert times_s[i] == pytest.approx(0.1, abs=1e-9)       # row 150 ran cycle 200: t = 0.1 s, not 0.075 s
    marks = [b for b in ent["/diarc/" + schema.EVENT_MARKS] if "Scalars:scalars" in b.schema.names]
    mark_s = _time_of(marks).astype("timedelta64[ns]").astype(np.int64) * 1e-9
    assert list(mark_s) == pytest.approx([0.1], abs=1e-9)   # the EMCY is a point on the z1 plot, at its time


def test_a_recording_with_missed_cycles_reads_back_on_the_times_they_ran(tmp_path):
    # Row i of a realtime run is the cycle k >= i that ran: the reader's time axis (metrics,
    # report, Theorem 1, exports) is the recorded t = k Ts, not i Ts.
    from motor_twin.telemetry.export import write_csv
    from motor_twin.telemetry.recording import read_recording
    from motor_twin.telemetry.rerun_sink import RerunTelemetry
    from rerun_helpers import assert_same_report

    session = load_session(None, ["duration_s=0.2", "drive.watchdog_cycles=100"])
    path = tmp_path / "skip.rrd"
    tel = RerunTelemetry(parse_rerun_modes([f"save={path}"]), ["diarc"])
    try:
        result = run_session(session, observers=[tel.streamer()], clock=SkippingClock())
    finally:
        tel.close()
    rec = result.recorder
    (run,) = read_recording(path)
    assert len(run.cycle) == rec.count == 350                # 400 scheduled, 50 missed
    assert run.t_s[99] == pytest.approx(0.0495) and run.t_s[100] == pytest.approx(0.075)   # row 100 ran k = 150
    assert np.array_equal(run.t_s, rec.view("t_s"))          # t = k Ts, bit for bit
    assert_same_report(run.report(), result.report)           # e_F's window, Theorem 1 over t
    csv_path = tmp_path / "skip.csv"
    write_csv(str(csv_path), [run])
    with open(csv_path, newline="") as fh:
        t_col = np.array([float(row["t_s"]) for row in csv.DictReader(fh)])
    assert np.array_equal(t_col, rec.view("t_s"))             # the export's time column too


@pytest.fixture(scope="module")
def cmp_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "cmp.rrd"
    results = record(path, short_session(), kinds=("diarc", "pid"))
    return path, results


def test_estimate_errors_in_percent_end_where_the_report_says(cmp_path):
    path, results = cmp_path
    ent = _read_chunks(Path(path))
    report = results[0].report["parameters"]
    for name, err in zip(report["names"], report["error_pct"]):
        cycle, values = _scalars(ent[f"/diarc/{schema.error_path(name)}"])
        n = results[0].recorder.count
        assert list(cycle) == list(range(0, n, 8))       # for display: every 8th cycle (4 ms)
        th = results[0].recorder.theta()[cycle[-1], report["names"].index(name)]
        truth = results[0].recorder.theta_true()[cycle[-1], report["names"].index(name)]
        assert values[-1] == pytest.approx(100 * (th - truth) / abs(truth), rel=1e-9)   # signed, in % of the truth
        assert abs(values[-1]) == pytest.approx(err, rel=0.05, abs=0.01)    # the report's, 3 cycles earlier
        assert abs(values[0]) > abs(values[-1])         # the run starts off the truth and converges
    assert not any(k.startswith("/pid/estimates") for k in ent)


def test_z1_carries_its_band_e_f_and_e_m(cmp_path):
    path, results = cmp_path
    ent = _read_chunks(Path(path))
    for label, result in zip(("diarc", "pid"), results):
        m = result.report["metrics"]
        _, band = _scalars(ent[f"/{label}/{schema.Z1_BAND}"])
        assert np.all(band == [-1.0, 1.0])                        # 1 um encoder: +-1 count in um
        _, marks = _scalars(ent[f"/{label}/{schema.Z1_MARKS}"])
        assert marks[0] == pytest.approx([-m["e_final_max_m"] * 1e6, m["e_final_max_m"] * 1e6])
        _, peak = _scalars(ent[f"/{label}/{schema.Z1_PEAK}"])
        assert abs(peak[0]) == pytest.approx(m["e_max_m"] * 1e6)


def test_the_results_table_and_the_session_are_text_a_person_reads(cmp_path):
    path, results = cmp_path
    ent = _read_chunks(Path(path))
    # static, logged again after each run: the viewer shows the last (the longest) one
    table = max((t[0] for b in ent["/" + schema.RESULTS_DOC] for t in b.column("TextDocument:text").to_pylist()),
                key=len)
    rows = [line for line in table.splitlines() if line.startswith("| diarc") or line.startswith("| pid")]
    assert len(rows) == 2                                          # both runs, after the last one ended
    e_f = results[1].report["metrics"]["e_final_max_m"] * 1e6
    assert f"{e_f:.2f}" in rows[1]
    text = ent["/diarc/" + schema.SESSION_TEXT][-1].column("TextDocument:text").to_pylist()[0][0]
    assert "point_to_point" in text and "| mass | kg |" in text and not text.lstrip().startswith("{")


class FakeLiveStream:
    """Stands in for the live viewer's stream: keeps the cycles each entity was sent."""

    def __init__(self, fail_on_flush=False):
        self.cycles: dict[str, list[int]] = {}
        self.fail_on_flush = fail_on_flush

    def send_columns(self, entity, index, columns, strict=True):
        cyc = next(c for c in index if c.timeline_name() == schema.CYCLE)
        self.cycles.setdefault(entity, []).extend(cyc.as_arrow_array().to_pylist())

    def log(self, *args, **kwargs):
        pass

    def send_blueprint(self, *args, **kwargs):
        pass

    def disconnect(self):
        pass

    def flush(self, timeout_sec):
        if self.fail_on_flush:
            raise RuntimeError("gRPC connection severed")


def _with_fake_live(tmp_path, live, modes=()):
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    warnings = []
    tel = RerunTelemetry(parse_rerun_modes([f"save={tmp_path / 'run.rrd'}", *modes]), ["diarc"], warn=warnings.append)
    tel.targets.append((live, True))          # as if a viewer were connected
    tel.viewers.append("rerun+http://127.0.0.1:1/proxy")
    tel.rec.streams.append(live)
    session = load_session(None, ["duration_s=0.5"])
    try:
        result = run_session(session, observers=[tel.streamer()])
    finally:
        tel.close()
    return tel, result, warnings


def test_a_live_viewer_gets_one_cycle_in_ten_and_the_file_every_cycle(tmp_path):
    from motor_twin.telemetry.recording import read_recording

    live = FakeLiveStream()
    tel, result, warnings = _with_fake_live(tmp_path, live)
    n = result.recorder.count
    _assert_one_row_per_block_with_the_peak(live.cycles["/diarc/tracking/z1_um"], result.recorder.view("z1_m"), 10)
    _assert_one_row_per_block_with_the_peak(live.cycles["/diarc/loop/compute_us"],
                                            result.recorder.view("compute_us"), 10)
    assert live.cycles["/diarc/" + schema.error_path("mass")] == list(range(0, n, 10))   # 10 >= 8: as sent
    (run,) = read_recording(tmp_path / "run.rrd")
    assert np.array_equal(run.cycle, np.arange(n))                        # the file: every cycle
    assert warnings == []
    assert "1 cycle in 10" in tel.live_summary() and "cycle to viewer p50" in tel.live_summary()


def test_live_rate_chooses_the_stride(tmp_path):
    live = FakeLiveStream()
    _, result, _ = _with_fake_live(tmp_path, live, modes=["live-rate=50"])
    _assert_one_row_per_block_with_the_peak(live.cycles["/diarc/tracking/z1_um"], result.recorder.view("z1_m"), 40)


def _assert_one_row_per_block_with_the_peak(rows, values, stride):
    """One row in ``stride`` (each batch's last block may be short), chosen where |value|
    peaks: the run's largest |value| is among them, and no row between two sent rows is
    larger than all three around it (it would be its own block's peak, so it was sent)."""
    n, v = len(values), np.abs(values)
    assert rows == sorted(set(rows)) and n / stride <= len(rows) <= n / stride + 12
    assert int(np.argmax(v)) in rows
    ends = [-1, *rows, n]
    for a, k, b in zip(ends, ends[1:], ends[2:]):
        around = max(v[k], v[a] if a >= 0 else 0.0, v[b] if b < n else 0.0)
        assert v[a + 1:b].max() <= around, (a, k, b)


def test_a_live_viewer_that_stops_taking_data_is_one_warning_and_the_file_is_complete(tmp_path):
    from motor_twin.telemetry.recording import read_recording

    _, result, warnings = _with_fake_live(tmp_path, FakeLiveStream(fail_on_flush=True))
    assert len(warnings) == 1 and "stopped taking data" in warnings[0] and "data still saved to" in warnings[0]
    (run,) = read_recording(tmp_path / "run.rrd")
    assert len(run.cycle) == result.recorder.count


@pytest.mark.parametrize("value", ["live-rate=0", "live-rate=fast", "live-rate=-5"])
def test_a_bad_live_rate_names_what_it_should_be(value):
    from motor_twin.config import ConfigError

    with pytest.raises(ConfigError, match="live-rate is the samples per second of session time"):
        parse_rerun_modes([value], "--rerun")
