"""A viewer that is absent or goes away never stops a session; the file is still complete.

No GUI: ``spawn`` is never exercised here. The connected case uses a headless
``rerun --serve-grpc`` bound to 127.0.0.1 on a free port. Time bounds are hang guards
(generous), not benchmarks.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from motor_twin.telemetry.recording import read_recording
from rerun_helpers import assert_same_report, record, short_session

HANG_GUARD_S = 30.0   # a session of ~0.1 s wall must end well within this, viewer or not


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_with_no_viewer_warns_once_and_saves_everything(tmp_path):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"        # nobody listens there
    warnings = []
    t0 = time.monotonic()
    (result,) = record(tmp_path / "run.rrd", short_session(), extra_modes=[f"connect={url}"],
                       warn=warnings.append)
    elapsed = time.monotonic() - t0
    assert elapsed < HANG_GUARD_S, f"session with an absent viewer took {elapsed:.1f} s"
    assert len(warnings) == 1 and f"no Rerun viewer at {url}" in warnings[0]
    assert "data still saved to" in warnings[0]
    (run,) = read_recording(tmp_path / "run.rrd")
    assert_same_report(run.report(), result.report)


def test_cli_connect_without_viewer_is_one_warning_line_and_exit_0(tmp_path):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    res = subprocess.run([sys.executable, "-m", "motor_twin.cli", "run", "--set", "duration_s=0.5",
                          "--rerun", f"connect={url}", "--rerun", "save=r.rrd"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=HANG_GUARD_S)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motor-twin: warning: no Rerun viewer at")
    assert (tmp_path / "r.rrd").stat().st_size > 0


@pytest.fixture
def headless_viewer():
    rerun_bin = Path(sys.executable).parent / "rerun"
    if not rerun_bin.exists():
        pytest.skip("the rerun binary of the rerun-sdk wheel is not next to this interpreter")
    port = free_port()
    proc = subprocess.Popen([str(rerun_bin), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "RUST_LOG": "off"}, start_new_session=True)

    def stop():
        # .venv/bin/rerun is a Python launcher that runs the real server as its child:
        # kill the whole process group, or the server outlives the test.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    deadline = time.monotonic() + 20.0
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop()
                pytest.skip("headless rerun server did not start here")
            time.sleep(0.05)
    yield stop, f"rerun+http://127.0.0.1:{port}/proxy"
    stop()


def test_streams_to_a_headless_viewer_without_warnings(tmp_path, headless_viewer):
    _, url = headless_viewer
    warnings = []
    (result,) = record(tmp_path / "run.rrd", short_session(), extra_modes=[f"connect={url}"],
                       warn=warnings.append)
    assert warnings == []
    (run,) = read_recording(tmp_path / "run.rrd")
    assert np.array_equal(run.signals["position_m"], result.recorder.view("position_m"))


def test_a_viewer_that_goes_away_mid_session_does_not_stop_it(tmp_path, headless_viewer):
    from motor_twin.config import parse_rerun_modes
    from motor_twin.runtime.session import run_session
    from motor_twin.telemetry.rerun_sink import RerunTelemetry

    stop_viewer, url = headless_viewer
    warnings = []
    session = short_session("duration_s=3")
    t0 = time.monotonic()
    tel = RerunTelemetry(parse_rerun_modes([f"save={tmp_path / 'run.rrd'}", f"connect={url}"]), ["diarc"],
                         warn=warnings.append)
    stop_viewer()                    # the viewer closes after the session connected to it
    try:
        result = run_session(session, observers=[tel.streamer()])
    finally:
        tel.close()
    elapsed = time.monotonic() - t0
    assert elapsed < HANG_GUARD_S, f"took {elapsed:.1f} s"
    # one line, naming the viewer that went away and where the data still went
    assert len(warnings) == 1 and f"the Rerun viewer at {url}" in warnings[0], warnings
    assert f"data still saved to {tmp_path / 'run.rrd'}" in warnings[0]
    (run,) = read_recording(tmp_path / "run.rrd")
    assert_same_report(run.report(), result.report)


@pytest.fixture
def fake_viewer(tmp_path, monkeypatch):
    """What ``--rerun spawn`` starts, without a display: a stand-in for the viewer binary
    that runs the wheel's real server headless on the port it is given."""
    import rerun_cli

    from motor_twin.telemetry import rerun_sink

    real = Path(rerun_cli.__file__).parent / "rerun"
    if not real.exists():
        pytest.skip("the rerun binary of the rerun-sdk wheel is not installed here")
    pidfile, argfile = tmp_path / "viewer.pid", tmp_path / "viewer.args"
    script = tmp_path / "fake-rerun"
    script.write_text(
        f"#!{sys.executable}\n"
        "import os, sys\n"
        f"open({str(argfile)!r}, 'w').write(' '.join(sys.argv[1:]))\n"
        f"open({str(pidfile)!r}, 'w').write(str(os.getpid()))\n"
        "port = next(a.split('=', 1)[1] for a in sys.argv if a.startswith('--port='))\n"
        f"os.execv({str(real)!r}, [{str(real)!r}, '--serve-grpc', '--bind', '127.0.0.1', '--port', port])\n")
    script.chmod(0o755)
    port = free_port()
    monkeypatch.setattr(rerun_sink, "_rerun_executable", lambda: str(script))
    monkeypatch.setattr(rerun_sink, "SPAWN_PORT", port)
    monkeypatch.setenv("RUST_LOG", "off")
    monkeypatch.setenv("DISPLAY", ":0")            # the stand-in needs none; spawn checks for one
    yield port, argfile
    if pidfile.exists():
        try:
            os.kill(int(pidfile.read_text()), signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_spawn_starts_the_viewer_and_streams_to_it(tmp_path, fake_viewer, capsys):
    from motor_twin.cli import main

    port, argfile = fake_viewer
    rc = main(["run", "--in-process", "--set", "duration_s=0.2", "--rerun", "spawn",
               "--rerun", f"save={tmp_path / 'run.rrd'}"])
    err = capsys.readouterr().err
    assert rc == 0
    assert f"--port={port}" in argfile.read_text()          # the viewer was started, on our port
    assert "warning" not in err.lower(), err
    (run,) = read_recording(tmp_path / "run.rrd")
    assert run.signals["position_m"].size == 400


def test_spawn_without_a_display_is_one_warning_and_the_file_is_still_written(tmp_path, monkeypatch, capsys):
    from motor_twin.cli import main

    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    rc = main(["run", "--in-process", "--set", "duration_s=0.1", "--rerun", "spawn",
               "--rerun", f"save={tmp_path / 'run.rrd'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 0
    assert len(err) == 1 and "no display for the Rerun viewer" in err[0] and "data still saved to" in err[0]
    (run,) = read_recording(tmp_path / "run.rrd")
    assert run.signals["position_m"].size == 200
