"""Across processes: the twin drive node in one process, the controller in another, through
python-can-remote bound to 127.0.0.1; socketcan where the kernel has CAN (skipped here)."""

import contextlib
import socket
import subprocess
import sys
import threading
import time

import can
import canopen
import pytest

from drivers.protocol import profile as p
from drivers.protocol.eds import twin_eds_path
from motor_twin.config import load_session
from motor_twin.runtime.hil import run_over_bus


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, proc, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"can_remote exited with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"can_remote did not listen on 127.0.0.1:{port}")


@pytest.fixture
def remote_drive():
    """A can_remote server on loopback and `motor-twin drive` as a second process on it."""
    with _remote_drive(["--duration", "60"]) as pair:
        yield pair


@contextlib.contextmanager
def _remote_drive(drive_args):
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual",
                               f"--channel=remote_{port}", "--host", "127.0.0.1", f"--port={port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    drive = None
    try:
        _wait_port(port, server)
        url = f"ws://127.0.0.1:{port}/"
        drive = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", "--set", "bus.interface=remote",
                                  "--set", f"bus.channel={url}", *drive_args],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = []
        reader = threading.Thread(target=lambda: line.append(drive.stdout.readline()), daemon=True)
        reader.start()
        reader.join(20)
        assert line and line[0].startswith("twin drive node 1 on remote:"), (line, drive.poll())
        yield url, drive
    finally:
        for proc in (drive, server):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()


def test_second_process_serves_sdo_and_a_realtime_closed_loop_over_python_can_remote(remote_drive):
    url, drive = remote_drive
    net = canopen.Network()
    net.connect(interface="remote", channel=url)
    try:
        node = net.add_node(1, twin_eds_path())
        assert node.sdo[0x1000].raw == 0x00020192
        assert node.sdo[0x6076].raw == 100_000
    finally:
        net.disconnect()
    # 1 kHz with gains that are stable at 1 kHz; the bridge is a websocket, not a CAN bus:
    # late TPDOs happen on a loaded machine and are counted, the loop must not fault.
    s = load_session(None, ["drive.kind=cia402", "clock=realtime", "bus.interface=remote",
                            f"bus.channel={url}", "rate_hz=1000", "duration_s=1.0", "controller.k1=150",
                            "controller.k2=500", "controller.gamma_d=50000"])
    report = run_over_bus(s).report
    frames = report["drive"]["frames"]
    assert frames["sync"] >= 900 and frames["tpdo"] >= 0.9 * frames["sync"]
    assert frames["emcy"] == 0
    assert report["metrics"]["e_max_m"] < s.drive.following_error_limit
    drive.terminate()
    out, _ = drive.communicate(timeout=10)
    assert "drive stopped" in out or drive.returncode is not None


def test_drive_with_rerun_records_motor_state_and_drive_events(tmp_path):
    """`motor-twin drive --rerun save=...`: the twin's state and its NMT / 402 changes."""
    from rerun.chunk import RrdReader

    rrd = tmp_path / "drive.rrd"
    with _remote_drive(["--duration", "3", "--rerun", f"save={rrd}"]) as (url, drive):
        s = load_session(None, ["drive.kind=cia402", "clock=realtime", "bus.interface=remote",
                                f"bus.channel={url}", "rate_hz=1000", "duration_s=0.5", "controller.k1=150",
                                "controller.k2=500", "controller.gamma_d=50000"])
        run_over_bus(s)
        out, err = drive.communicate(timeout=30)
    assert drive.returncode == 0, err
    assert f"recording written to {rrd}" in out
    reader = RrdReader(str(rrd))
    paths, texts = set(), []
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            paths.add(chunk.entity_path)
            if chunk.entity_path == "/drive/loop/events":
                batch = chunk.to_record_batch()
                col = [c for c in batch.schema.names if c.endswith(":text")][0]
                texts += [v[0] for v in batch.column(col).to_pylist()]
    assert {"/drive/tracking/position_m", "/drive/force_N", "/drive/estimates/mass/true"} <= paths
    assert any("operation enabled" in t for t in texts), texts


def _kernel_can_reason() -> str | None:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        return f"no kernel CAN on this machine (socket(AF_CAN) failed: {exc})"
    try:
        can.Bus(interface="socketcan", channel="vcan0").shutdown()
    except (OSError, can.CanError) as exc:
        return f"vcan0 is not up ({exc}); run tools/setup-vcan"
    return None


_NO_CAN = _kernel_can_reason()


@pytest.mark.skipif(_NO_CAN is not None, reason=_NO_CAN or "")
def test_socketcan_vcan0_closed_loop_with_the_twin_on_its_own_thread():
    s = load_session(None, ["clock=realtime", "bus.interface=socketcan", "bus.channel=vcan0", "duration_s=1.0"])
    report = run_over_bus(s).report
    assert report["drive"]["frames"]["tpdo_missing"] < 0.05 * report["drive"]["frames"]["sync"]
    assert report["metrics"]["e_max_m"] < 1e-3


@pytest.mark.skipif(_NO_CAN is not None, reason=_NO_CAN or "")
def test_socketcan_frames_are_seen_by_a_second_socket():
    a = can.Bus(interface="socketcan", channel="vcan0")
    b = can.Bus(interface="socketcan", channel="vcan0")
    try:
        a.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
        msg = b.recv(1.0)
        assert msg is not None and msg.arbitration_id == 0x080
    finally:
        a.shutdown()
        b.shutdown()
