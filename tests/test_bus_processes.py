"""Across processes: the twin drive node in one process, the controller in another, through
python-can-remote bound to 127.0.0.1; socketcan where the kernel has CAN (marked kernel_can:
tools/test-kernel-can runs them on a real kernel, more of them in test_kernel_can.py)."""

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time

import can
import canopen
import pytest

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


@contextlib.contextmanager
def _remote_drive(drive_args, clock="lockstep"):
    """A can_remote server on loopback and `motor-twin drive` as a second process on it."""
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual",
                               f"--channel=remote_{port}", "--host", "127.0.0.1", f"--port={port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    drive = None
    try:
        _wait_port(port, server)
        url = f"ws://127.0.0.1:{port}/"
        drive = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", "--clock", clock,
                                  "--set", "bus.interface=remote", "--set", f"bus.channel={url}", *drive_args],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = []
        reader = threading.Thread(target=lambda: line.append(drive.stdout.readline()), daemon=True)
        reader.start()
        reader.join(60)
        assert line and line[0].startswith("twin drive node 1 on remote:"), (line, drive.poll())
        yield url, drive
    finally:
        for proc in (drive, server):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)


def _across(url, *overrides):
    """The master's session against the drive in the other process, lockstep."""
    return load_session(None, ["drive.kind=cia402", "clock=lockstep", "bus.interface=remote",
                               f"bus.channel={url}", *overrides])


def _stop(drive) -> str:
    """SIGTERM, as a service manager stops it: the drive reports and exits 0."""
    drive.terminate()
    out, err = drive.communicate(timeout=30)
    assert drive.returncode == 0, err
    return out


def test_a_second_process_serves_sdo_to_canopens_own_client():
    with _remote_drive([], clock="realtime") as (url, drive):
        net = canopen.Network()
        net.connect(interface="remote", channel=url)
        try:
            node = net.add_node(1, twin_eds_path())
            assert node.sdo[0x1000].raw == 0x00020192
            assert node.sdo[0x6076].raw == 100_000
        finally:
            net.disconnect()
        out = _stop(drive)
    assert "drive stopped (interrupted): NMT pre-operational, switch on disabled;" in out


def test_lockstep_across_processes_gives_the_in_process_figures_run_after_run(tmp_path):
    """The twin in its own process (`motor-twin drive --clock lockstep`), the master in this
    one over python-can-remote: the motor moves one period per SYNC, the master waits for
    every TPDO, so wall time (a websocket, a loaded machine) changes nothing. Two fresh
    drives in a row give the figures of the in-process lockstep run, to the last bit."""
    here = run_over_bus(load_session(None, [f"bus.channel=procs_{os.getpid()}", "duration_s=1.0"])).report
    for attempt in range(2):
        report_path = tmp_path / f"drive{attempt}.json"
        with _remote_drive(["--report", str(report_path)]) as (url, drive):
            there = run_over_bus(_across(url, "duration_s=1.0")).report
            out = _stop(drive)
        assert there["metrics"] == here["metrics"]
        assert there["parameters"]["final"] == here["parameters"]["final"]
        assert there["drive"]["frames"] == {k: v for k, v in here["drive"]["frames"].items()}
        assert there["drive"]["frames"]["tpdo_missing"] == 0 and there["drive"]["frames"]["sync"] == 2001
        served = json.loads(report_path.read_text())
        assert served["ended"] == "interrupted" and served["frames"]["sync"] == 2001
        assert served["faults"] == [] and "2001 SYNC, 2001 RPDO, 2001 TPDO" in out


def test_drive_with_rerun_records_motor_state_and_drive_events(tmp_path):
    """`motor-twin drive --rerun save=...`: the twin's state and its NMT / 402 changes."""
    from rerun.chunk import RrdReader

    rrd = tmp_path / "drive.rrd"
    with _remote_drive(["--rerun", f"save={rrd}"]) as (url, drive):
        run_over_bus(_across(url, "duration_s=0.5"))
        out = _stop(drive)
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


@pytest.mark.kernel_can
def test_socketcan_vcan0_closed_loop_in_lockstep_gives_the_in_process_figures():
    """The twin served from its own thread on vcan0 (a real kernel's CAN stack), lockstep."""
    s = load_session(None, ["bus.interface=socketcan", "bus.channel=vcan0", "duration_s=1.0"])
    report = run_over_bus(s).report
    here = run_over_bus(load_session(None, [f"bus.channel=vcan_ref_{os.getpid()}", "duration_s=1.0"])).report
    assert report["metrics"] == here["metrics"]
    assert report["drive"]["frames"]["tpdo_missing"] == 0


@pytest.mark.kernel_can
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
