"""Heartbeats across clocks, across processes over python-can-remote on 127.0.0.1, with a CPU
hog beside: a lockstep master heard by a drive whose consumer runs on the wall clock, and a
twin served in lockstep that notices its master killed by the wall clock and takes the next."""

import contextlib
import json
import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import canopen
import pytest

from bus_helpers import channel

from drivers.cia402.master import Cia402Drive
from drivers.protocol import profile as p
from drivers.protocol.eds import twin_eds_path
from drivers.twin.node import TwinNode
from motor_twin.config import load_session
from motor_twin.runtime.hil import run_over_bus
from motor_twin.runtime.timing import BusTiming
from test_bus_processes import _across, _free_port, _master_process, _moving_tpdo, _remote_drive, _wait_for, _wait_port

_EMCY_HEARTBEAT = b"\x30\x81"
# the master's heartbeat every 20 ms (40 cycles at 2 kHz: at least 480 ms of the slow drive's
# wall time), its consumer at 400 ms: a heartbeat by cycle time only starves it, one by the
# wall clock as well meets it 20 times over, so a stall of a loaded machine (150 ms of silence
# has been seen on a 2-core machine at load 8 with a core hogged) is not what is tested
_SLOW_DRIVE_SESSION = ["master.heartbeat_ms=20", "drive.heartbeat_timeout_ms=400"]


@pytest.fixture
def cpu_hog():
    """A process that keeps one core busy for the whole test (of the 2 this machine has)."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    yield hog
    hog.kill()
    hog.wait(10)


@contextlib.contextmanager
def _server():
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual",
                               f"--channel=hb_{port}", "--host", "127.0.0.1", f"--port={port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_port(port, server)
        yield f"ws://127.0.0.1:{port}/"
    finally:
        server.kill()
        server.wait(10)


def _lines(stream, into: list) -> threading.Thread:
    """Every line of ``stream`` into ``into``, as it comes."""
    reader = threading.Thread(target=lambda: into.extend(iter(stream.readline, "")), daemon=True)
    reader.start()
    return reader


def _until(lines: list, prefix: str, timeout_s: float = 60.0) -> str | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in list(lines):
            if line.startswith(prefix):
                return line
        time.sleep(0.02)
    return None


def _kill_mid_move(url, sniffer, *settings) -> float:
    """A lockstep master process on ``url``, killed with SIGKILL once the axis moves; when."""
    master = _master_process(url, "--clock", "lockstep", "--set", "duration_s=60", *settings)
    try:
        moving = _wait_for(sniffer, _moving_tpdo)
        if moving is None and master.poll() is not None:
            pytest.fail(f"the master ended (exit {master.returncode}) before the axis moved: "
                        + master.stderr.read()[-600:])
        assert moving is not None, "the axis never moved"
        master.kill()
        killed_s = time.monotonic()
        master.wait(10)
        return killed_s
    finally:
        if master.poll() is None:
            master.kill()
            master.wait(10)


def test_a_slow_drive_timing_heartbeats_by_the_wall_clock_hears_a_live_master_and_loses_a_killed_one(
        tmp_path, cpu_hog):
    """The drive takes 12 ms of wall time per SYNC at 2 kHz (24x slower than real time) and
    times the master's heartbeat by its monotonic clock (0x1016: 400 ms). A lockstep session
    of 1000 cycles (more than 12 s of wall time) completes with no heartbeat event: the
    master heartbeats every 20 ms of wall time, not only every 40 cycles (at least 480 ms
    here). Then a master killed mid-move: the drive's wall-clock consumer fires, having
    measured about its 400 ms of silence (with slack for a loaded machine)."""
    report_path = tmp_path / "slow_drive.json"
    with _server() as url:
        drive = subprocess.Popen([sys.executable, str(Path(__file__).parent / "slow_drive.py"), url,
                                  str(report_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out: list[str] = []
        try:
            _lines(drive.stdout, out)
            assert _until(out, "slow drive node 1 on ") is not None, drive.poll()
            report = run_over_bus(_across(url, "duration_s=0.5", *_SLOW_DRIVE_SESSION)).report
            assert report["ended"] == "completed", report.get("fault")
            assert report["drive"]["frames"]["sync"] >= 1001 and report["drive"]["frames"]["tpdo_missing"] == 0
            assert report["drive"]["frames"]["heartbeat_wall"] > 0           # the wall clock's own
            assert not [line for line in out if line.startswith("heartbeat event")], out
            sniffer = can.Bus(interface="remote", channel=url)
            try:
                _kill_mid_move(url, sniffer, *[a for o in _SLOW_DRIVE_SESSION for a in ("--set", o)])
                emcy = _wait_for(sniffer, lambda m: m.arbitration_id == 0x81 and bytes(m.data[:2]) == _EMCY_HEARTBEAT,
                                 timeout_s=30)
            finally:
                sniffer.shutdown()
            assert emcy is not None, "no EMCY 0x8130 (heartbeat) from the drive"
        finally:
            drive.terminate()
            drive.wait(30)
    served = json.loads(report_path.read_text())
    (event,) = served["events"]                    # the kill's, and only it
    assert event["node"] == 127 and event["timeout_s"] == pytest.approx(0.400)
    # noticed by the wall-clock timer (no SYNC came after the kill: without that timer it is
    # never noticed) at 400 ms of silence; the upper bound leaves a loaded machine its stalls
    assert 0.400 < event["silence_s"] < 2.0, event


def test_a_twin_served_in_lockstep_notices_its_master_killed_and_takes_the_next(tmp_path, cpu_hog):
    """`motor-twin drive --clock lockstep`, its master killed with SIGKILL mid-move: no SYNC
    comes any more, but the twin's consumer also runs on the wall clock (0x1016's 50 ms, and
    at least 250 ms there). Within 0.5 s of the master's last sign of life (by the twin's own
    clock; the test's own end-to-end bound is 2 s, for a loaded machine) EMCY 0x8130, the axis quick-stopped and not enabled, no
    force held, NMT pre-operational, one line on the drive's terminal; the next run works."""
    report_path = tmp_path / "drive.json"
    with _remote_drive(["--report", str(report_path)]) as (url, drive):
        err: list[str] = []
        _lines(drive.stderr, err)
        sniffer = can.Bus(interface="remote", channel=url)
        try:
            killed_s = _kill_mid_move(url, sniffer)
            emcy = _wait_for(sniffer, lambda m: m.arbitration_id == 0x81 and bytes(m.data[:2]) == _EMCY_HEARTBEAT,
                             timeout_s=30)
            emcy_after_s = time.monotonic() - killed_s
            assert emcy is not None, "no EMCY 0x8130 (heartbeat) from the drive"
            # its own heartbeat (0x1017, written by the dead master) says NMT pre-operational
            nmt = _wait_for(sniffer, lambda m: m.arbitration_id == 0x701 and m.dlc == 1, timeout_s=10)
        finally:
            sniffer.shutdown()
        assert emcy_after_s < 2.0, emcy_after_s
        assert nmt is not None and nmt.data[0] == 0x7F
        net = canopen.Network()
        net.connect(interface="remote", channel=url)
        try:
            node = net.add_node(1, twin_eds_path())
            assert node.sdo[0x6041].raw & 0x4F == 0x40           # switch on disabled
            assert node.sdo[0x6077].raw == 0                     # no force held
        finally:
            net.disconnect()
        line = _until(err, "motor-twin: drive: node 1 lost its master", timeout_s=10)
        assert line is not None, err
        silent_ms = float(re.search(r"silent for (\d+) ms of wall time", line).group(1))
        assert 250 <= silent_ms < 1500, line                    # (printed to the ms; a loaded machine stalls)
        assert "quick stop (0x6007 = 3), the axis at rest, EMCY 0x8130 sent; now NMT pre-operational, switch on disabled, " \
               "force actual 0: ready for the next master" in line
        after = run_over_bus(_across(url, "duration_s=0.5")).report       # the next master
        assert after["ended"] == "completed" and after["metrics"]["e_rms_m"] < 5e-6
        drive.terminate()                  # its stderr is this test's reader's: wait, not communicate
        assert drive.wait(30) == 0
    assert len([e for e in err if "lost its master" in e]) == 1, err       # one line, and no false one
    served = json.loads(report_path.read_text())
    assert [loss["node"] for loss in served["heartbeat_losses"]] == [127]
    assert served["frames"]["ignored"] == 0          # every heartbeat of the masters was one it watched
    assert served["notices"] == [line.removeprefix("motor-twin: drive: ").rstrip("\n")]


_LATE_S = 0.15                     # three times the drive's 50 ms consumer time


class _LateTwin(TwinNode):
    """The twin, late once with an SDO answer (enable operation) and once with its TPDOs."""

    late_sync = 50

    def _sdo_write(self, index, subindex, od, data):
        if index == p.CONTROLWORD and od.decode_raw(data) == p.CW_ENABLE_OPERATION:
            time.sleep(_LATE_S)
        super()._sdo_write(index, subindex, od, data)

    def _on_sync(self, now):
        if self.counts["sync"] == self.late_sync:
            time.sleep(_LATE_S)
        super()._on_sync(now)


def test_the_master_heartbeats_by_the_wall_clock_while_an_sdo_answer_or_a_tpdo_is_late():
    """A drive on a plain python-can virtual bus, served from its thread, answers one SDO and
    one SYNC 150 ms late; the lockstep master keeps heartbeating meanwhile (every 10 ms of
    wall time; at least 3 asked here, so a loaded machine still meets it), for a consumer
    on the wall clock would take 50 ms of silence for a dead master."""
    ch = channel()
    session = load_session(None, [f"bus.channel={ch}", "clock=lockstep"])
    master_bus, twin_bus, sniffer = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    twin = _LateTwin(twin_bus, session)
    stop = threading.Event()
    server = threading.Thread(target=twin.serve, args=(stop,), daemon=True)
    server.start()
    master = Cia402Drive(master_bus, session, BusTiming(session.bus.bitrate))
    try:
        master.configure()
        master.enable()
        for k in range(2 * _LateTwin.late_sync):
            master.read(k * session.period_s)
            master.write(0.0)
    finally:
        master.disable()
        stop.set()
        server.join(5)
    frames = []
    msg = sniffer.recv(0)
    while msg is not None:
        frames.append(msg)
        msg = sniffer.recv(0)
    for bus in (master_bus, twin_bus, sniffer):
        bus.shutdown()
    enable = struct.pack("<BHBH", 0x2B, p.CONTROLWORD, 0, p.CW_ENABLE_OPERATION)
    asked = next(i for i, f in enumerate(frames) if f.arbitration_id == 0x601 and bytes(f.data[:6]) == enable)
    answered = next(i for i in range(asked, len(frames)) if frames[i].arbitration_id == 0x581)
    syncs = [i for i, f in enumerate(frames) if f.arbitration_id == 0x080]
    late_sync = syncs[_LateTwin.late_sync - 1]
    tpdo = next(i for i in range(late_sync, len(frames)) if frames[i].arbitration_id == 0x181)
    for what, first, last in (("SDO answer", asked, answered), ("TPDO", late_sync, tpdo)):
        assert frames[last].timestamp - frames[first].timestamp >= _LATE_S - 0.01, what
        heartbeats = [f for f in frames[first:last] if f.arbitration_id == 0x77F]
        assert len(heartbeats) >= 3, (what, len(heartbeats))
    assert master.stats()["frames"]["heartbeat_wall"] >= 3


@pytest.mark.parametrize("option, state", [("quick_stop", p.SWITCH_ON_DISABLED), ("fault", p.FAULT),
                                           ("disable_voltage", p.SWITCH_ON_DISABLED), ("none", p.SWITCH_ON_DISABLED)])
def test_a_twin_serving_alone_in_lockstep_reacts_to_a_master_that_hangs_as_0x6007_says(option, state):
    """The twin served as `motor-twin drive` serves it (its wall-clock consumer on), in
    lockstep; the master moves the axis, then stops cycling (hung: no SYNC, no heartbeat).
    Whatever 0x6007 says, the twin ends NMT pre-operational, not enabled, no force, with
    EMCY 0x8130 and one notice; a quick stop has brought the axis to rest first."""
    ch = channel()
    session = load_session(None, [f"bus.channel={ch}", "clock=lockstep", f"drive.abort_connection={option}"])
    master_bus, twin_bus, sniffer = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    twin = TwinNode(twin_bus, session)
    stop = threading.Event()
    server = threading.Thread(target=twin.serve, args=(stop,), kwargs={"wall_clock_consumer": True}, daemon=True)
    server.start()
    master = Cia402Drive(master_bus, session, BusTiming(session.bus.bitrate))
    try:
        master.configure()
        master.enable()
        k = 0
        while abs(twin.plant.velocity_m_s) < 0.05:          # under way
            master.read(k * session.period_s)
            master.write(30.0)
            k += 1
        deadline = time.monotonic() + 10.0
        while twin.nmt_state == p.NMT_OPERATIONAL and time.monotonic() < deadline:
            time.sleep(0.01)                                  # the master hangs
    finally:
        stop.set()
        server.join(5)
        master.close()
    codes = []
    msg = sniffer.recv(0)
    while msg is not None:
        if msg.arbitration_id == 0x81:
            codes.append(bytes(msg.data[:2]))
        msg = sniffer.recv(0)
    for bus in (master_bus, twin_bus, sniffer):
        bus.shutdown()
    assert twin.nmt_state == p.NMT_PRE_OPERATIONAL and twin.state == state
    assert twin.object_value(p.TORQUE_ACTUAL) == 0 and twin.applied_force_N == 0.0
    assert _EMCY_HEARTBEAT in codes and [n for _, n in twin.heartbeat_losses] == [127]
    (notice,) = twin.notices
    assert "node 1 lost its master: node 127 silent for " in notice and "now NMT pre-operational" in notice
    if option == "quick_stop":
        assert abs(twin.plant.velocity_m_s) <= 2e-3 and "the axis at rest" in notice
    else:
        assert abs(twin.plant.velocity_m_s) >= 0.05 and "the axis coasting" in notice
