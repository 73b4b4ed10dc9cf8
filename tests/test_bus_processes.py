"""Across processes: the twin drive node in one process, the controller in another, through
python-can-remote bound to 127.0.0.1; socketcan where the kernel has CAN (marked kernel_can:
tools/test-kernel-can runs them on a real kernel, more of them in test_kernel_can.py)."""

import contextlib
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import canopen
import pytest

from drivers.protocol import profile as p
from drivers.protocol.eds import twin_eds_path
from motor_twin.config import load_session
from motor_twin.runtime.hil import run_over_bus

from terminal import assert_within_columns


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
        assert line and line[0].startswith("twin drive node ") and " on remote:" in line[0], (line, drive.poll())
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
    assert "drive stopped (interrupted): NMT pre-operational, switch on disabled\n" in out
    assert_within_columns(out, url)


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
        # every frame the same, but the drive's own heartbeats: those it sends by the wall clock
        cyclic = ("sync", "tpdo", "rpdo", "heartbeat_out", "tpdo_missing", "emcy", "unknown")
        assert {k: there["drive"]["frames"][k] for k in cyclic} == {k: here["drive"]["frames"][k] for k in cyclic}
        # 2000 cycles, the quick stop (1 s ends mid-move), the shutdown cycle
        syncs = here["drive"]["frames"]["sync"]
        assert syncs > 2001 and there["drive"]["stopped"] == here["drive"]["stopped"]
        served = json.loads(report_path.read_text())
        assert served["ended"] == "interrupted" and served["frames"]["sync"] == syncs
        assert served["faults"] == [] and served["heartbeat_losses"] == []
        assert f"{syncs} SYNC, {syncs} RPDO, {syncs} TPDO" in out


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
    s = load_session(None, ["bus.interface=socketcan", "bus.channel=vcan0", "duration_s=1.0",
                            "drive.sdo_timeout_s=5"])       # a slow guest (see test_kernel_can.py)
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


def test_diarc_tracks_a_drive_that_is_not_the_twin_across_processes(tmp_path):
    """The Acme drive (its own dictionary: node 5, 250 N, 0.5 um encoder counted in 0.1 um,
    two TPDOs) served by another process in lockstep; the master reads what it needs from it."""
    from acme_drive import DRIVE, MASTER, write_eds

    eds = write_eds(tmp_path / "acme.eds")
    with _remote_drive([f"--set={o}" for o in DRIVE] + [f"--set=drive.eds={eds}"]) as (url, drive):
        report = run_over_bus(_across(url, *MASTER, f"drive.eds={eds}", "duration_s=4.5")).report
        _stop(drive)
    assert report["metrics"]["e_rms_m"] < 3e-6
    truth = [2.75, 11.25, 6.25, 5.0]                     # the drive side's own motor (defaults)
    for name, estimate, true in zip(report["parameters"]["names"], report["parameters"]["final"], truth):
        assert estimate == pytest.approx(true, rel=0.05), name
    assert report["drive"]["drive"]["rated_force_N"] == 250.0


def _wait_for(bus, match, timeout_s=60.0):
    """Frames from ``bus`` until ``match(frame)``; the frame, or None after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(0.5)
        if msg is not None and match(msg):
            return msg
    return None


def _moving_tpdo(msg, node: int = 1, units_per_m: float = 1e6) -> bool:
    """A TPDO1 of ``node`` saying operation enabled, at a position away from the start."""
    if msg.arbitration_id != 0x180 + node or msg.dlc < 6:
        return False
    sw, pos = struct.unpack_from("<Hi", bytes(msg.data))
    return sw & 0x6F == 0x27 and abs(pos) > 0.02 * units_per_m      # 20 mm into the first move


def _master_process(url, *settings):
    return subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "run", "--drive", "cia402",
                             "--set", "bus.interface=remote", "--set", f"bus.channel={url}", *settings],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("which", ["twin", "acme"])
def test_kill_9_of_the_master_mid_move_quick_stops_the_drive_by_its_heartbeat_consumer(tmp_path, which):
    """The master writes 0x1016 (its heartbeat timeout, 1 s here) and 0x6007 = quick stop; killed with
    SIGKILL mid-move, it says nothing more. The realtime drive (its SYNC watchdog off, so
    only the heartbeat guards it) sends EMCY 0x8130 and brakes the axis to rest. For the twin
    and for the Acme drive (its own dictionary)."""
    from acme_drive import DRIVE, MASTER, write_eds

    report = tmp_path / "drive.json"
    node, units_per_m, drive_args, master_args, eds_path = 1, 1e6, [], [], twin_eds_path()
    if which == "acme":
        eds_path = write_eds(tmp_path / "acme.eds")
        node, units_per_m = 5, 1e7
        drive_args = [f"--set={o}" for o in DRIVE + [f"drive.eds={eds_path}"]]
        master_args = [a for o in MASTER + [f"drive.eds={eds_path}"] for a in ("--set", o)]
    # realtime over a websocket on a loaded machine misses cycles and lags: limits wide enough
    # that the axis is still under control when the master is killed (the test is the kill),
    # and a heartbeat timeout no stall of a busy CI machine reaches (one took the 50 ms default
    # before the axis had moved: the drive quick-stopped a master that was alive)
    loose = ["--set", "drive.watchdog_cycles=10000", "--set", "drive.following_error_limit=0.5",
             "--set", "drive.position_limits=[-3, 3]", "--set", "drive.heartbeat_timeout_ms=1000"]
    with _remote_drive([*drive_args, *loose, "--report", str(report)], clock="realtime") as (url, drive):
        sniffer = can.Bus(interface="remote", channel=url)
        try:
            master = _master_process(url, "--clock", "realtime", "--set", "rate_hz=1000", "--set", "controller.k1=150",
                                     "--set", "controller.k2=500", "--set", "controller.gamma_d=50000",
                                     *loose, "--set", "duration_s=30", *master_args)
            try:
                moving = _wait_for(sniffer, lambda m: _moving_tpdo(m, node, units_per_m))
                if moving is None and master.poll() is not None:
                    pytest.fail(f"the master ended (exit {master.returncode}) before the axis moved: "
                                + master.stderr.read()[-600:])
                assert moving is not None, "the axis never moved"
                master.kill()
                master.wait(10)
                emcy = _wait_for(sniffer, lambda m: m.arbitration_id == 0x80 + node and bytes(m.data[:2]) == b"\x30\x81")
                assert emcy is not None, "no EMCY 0x8130 (heartbeat) from the drive"
            finally:
                if master.poll() is None:
                    master.kill()
        finally:
            sniffer.shutdown()
        net = canopen.Network()
        net.connect(interface="remote", channel=url)
        try:
            remote = net.add_node(node, eds_path)
            deadline = time.monotonic() + 30
            while remote.sdo[0x6041].raw & 0x4F != 0x40 and time.monotonic() < deadline:
                time.sleep(0.05)                               # braking, then switch on disabled
            assert remote.sdo[0x6041].raw & 0x4F == 0x40
            assert remote.sdo[0x6077].raw == 0                 # no force held
        finally:
            net.disconnect()
        _stop(drive)
    served = json.loads(report.read_text())
    (loss,) = served["heartbeat_losses"]
    assert loss["node"] == 127 and served["faults"] == []      # a quick stop, not a fault


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_mid_move_quick_stops_to_rest_and_writes_every_output(tmp_path, how):
    """Ctrl-C or SIGTERM to `motor-twin run` mid-move: quick stop to rest, shutdown after
    it, and the report, frame log and recording written up to the signal (ended: interrupted)."""
    import signal

    with _remote_drive([]) as (url, drive):
        sniffer = can.Bus(interface="remote", channel=url)
        try:
            master = _master_process(url, "--set", "duration_s=60", "--report", str(tmp_path / "run.json"),
                                     "--frames", str(tmp_path / "run.log"), "--rerun", f"save={tmp_path / 'run.rrd'}")
            assert _wait_for(sniffer, _moving_tpdo) is not None, "the axis never moved"
            master.send_signal(getattr(signal, how))
            out, err = master.communicate(timeout=60)
        finally:
            sniffer.shutdown()
        _stop(drive)
    assert master.returncode == 130 and "motor-twin: interrupted" in err, err
    assert "run interrupted" in out and "report written to" in out and "frames written to" in out
    report = json.loads((tmp_path / "run.json").read_text())
    assert report["ended"] == "interrupted" and report["drive"]["stopped"].startswith("quick stop, then switch on disabled")
    rpdos = [struct.unpack("<Hhi", bytes(f.data))[:2] for f in can.LogReader(str(tmp_path / "run.log"))
             if f.arbitration_id == 0x201]
    stop = [i for i, r in enumerate(rpdos) if r == (p.CW_QUICK_STOP, 0)]
    assert stop and rpdos[-1] == (p.CW_SHUTDOWN, 0) and stop[-1] == len(rpdos) - 2
    from motor_twin.telemetry.recording import read_recording

    (run,) = read_recording(tmp_path / "run.rrd")
    assert run.report()["ended"] == "interrupted" and len(run.cycle) == report["loop"]["cycles"]


def test_scan_and_check_drive_read_a_live_drive_without_enabling_it(tmp_path):
    from acme_drive import DRIVE, MASTER, PRODUCT, VENDOR, write_eds

    eds = write_eds(tmp_path / "acme.eds")
    with _remote_drive([f"--set={o}" for o in DRIVE] + [f"--set=drive.eds={eds}"]) as (url, drive):
        bus = ["--set", "bus.interface=remote", "--set", f"bus.channel={url}"]
        scan = subprocess.run([sys.executable, "-m", "motor_twin.cli", "scan", *bus], capture_output=True, text=True,
                              timeout=120)
        master = [a for o in MASTER + [f"drive.eds={eds}", "drive.kind=cia402"] for a in ("--set", o)]
        default = str(Path(__file__).parent.parent / "configs" / "default.yaml")
        ok = subprocess.run([sys.executable, "-m", "motor_twin.cli", "check", default, "--drive", *bus, *master],
                            capture_output=True, text=True, timeout=120)
        wrong = subprocess.run([sys.executable, "-m", "motor_twin.cli", "check", default, "--drive", *bus, *master,
                                "--set", "encoder.resolution=5e-7"], capture_output=True, text=True, timeout=120)
        out = _stop(drive)
    assert scan.returncode == 0, scan.stderr
    assert (f"node   5: device type 0x00020192 (CiA 402), NMT pre-operational\n"
            f"          vendor 0x{VENDOR:08X}, product 0x{PRODUCT:08X}, revision 0x00020003") in scan.stdout
    assert_within_columns(scan.stdout + ok.stdout + out, url, eds)
    assert ok.returncode == 0, ok.stderr
    assert "drive: position unit 1e-07 m = encoder.resolution; 5 units per encoder increment" in ok.stdout
    assert "drive: node 5 fits" in ok.stdout
    assert wrong.returncode == 1 and wrong.stderr.count("\n") == 1
    assert "counts position 0x6064 in units of 1e-07 m (0x60A8 = 0xF9010000) but encoder.resolution is 5e-07 m" in wrong.stderr
    assert "0 SYNC, 0 RPDO, 0 TPDO" in out and "switch on disabled" in out       # nothing was enabled
