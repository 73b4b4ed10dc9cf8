"""Telemetry out of the control process: the loop fills shared memory, a child process owns
the Rerun stream; the recording is the same, and a dying child is one warning line."""

from multiprocessing import shared_memory

import numpy as np
import pytest

from motor_twin.config import parse_rerun_modes
from motor_twin.runtime.session import run_session
from motor_twin.telemetry.child import TelemetryProcess
from motor_twin.telemetry.recording import read_recording
from rerun_helpers import assert_same_report, short_session


def _gone(recorder) -> bool:
    for shm in recorder.segments.values():
        try:
            shared_memory.SharedMemory(name=shm.name).close()
            return False
        except FileNotFoundError:
            pass
    return True


@pytest.mark.parametrize("chunk", [None, 256], ids=["one-chunk", "chunked"])
def test_a_recording_streamed_by_the_child_holds_every_sample_and_the_same_report(tmp_path, monkeypatch, chunk):
    """Also when the shared buffers hold one chunk of the run (a day's run in bounded memory):
    the child reads the chunks that left them from the recorder's store."""
    from motor_twin.runtime.hil import run_over_bus
    from motor_twin.telemetry import recorder as recorder_module

    if chunk:
        monkeypatch.setattr(recorder_module, "CHUNK_CYCLES", chunk)
    path = tmp_path / "child.rrd"
    warnings = []
    tel = TelemetryProcess(parse_rerun_modes([f"save={path}"]), ["diarc"], warn=warnings.append)
    try:
        result = run_over_bus(short_session("bus.channel=child_1"), observers=[tel.streamer()])
    finally:
        tel.close()
    assert warnings == [] and not tel.process.is_alive()
    rec = result.recorder
    assert rec.segments and _gone(rec)                # shared memory, and no name left in /dev/shm
    assert (rec.chunk == chunk) if chunk else (rec.chunk == rec.cycles)
    (run,) = read_recording(path)
    for name in ("position_m", "desired_m", "force_cmd_N", "compute_us"):
        assert np.array_equal(run.signals[name], rec.view(name)), name
    assert np.array_equal(run.estimates["mass"], rec.theta()[:, 0])
    assert np.array_equal(run.channels["bus_load_pct"], rec.view("bus_load_pct"))
    # events went over the pipe: the drive's enable (before the loop) and its shutdown (after)
    assert [text.split(":")[0] for _, _, text in run.events][:1] == ["node 1 on virtual"]
    assert "shutdown" in run.events[-1][2]
    assert_same_report(run.report(), result.report)


class KillTheChild:
    """An observer that kills the telemetry process once the run has started."""

    def __init__(self, tel):
        self.tel = tel

    def start(self, recorder, info):
        self.tel.process.kill()
        self.tel.process.join()

    def stop(self):
        pass


def test_a_child_that_dies_mid_run_is_one_warning_and_the_run_goes_on(tmp_path):
    path = tmp_path / "dies.rrd"
    warnings = []
    tel = TelemetryProcess(parse_rerun_modes([f"save={path}"]), ["diarc"], warn=warnings.append)
    try:
        result = run_session(short_session(), observers=[tel.streamer(), KillTheChild(tel)])
    finally:
        tel.close()
    assert result.recorder.count == 3000 and result.report["metrics"]["e_rms_m"] > 0   # the run ended normally
    assert len(warnings) == 1 and "the telemetry process died" in warnings[0], warnings
    assert "the session runs on without Rerun" in warnings[0] and str(path) in warnings[0]
    assert _gone(result.recorder)


def test_a_recorder_outside_the_process_telemetry_is_not_shared():
    from motor_twin.telemetry.recorder import Recorder

    assert Recorder(10, ()).segments == {}
    with pytest.raises(ValueError, match="not in shared memory"):
        Recorder(10, ()).shared_spec()
