"""SocketCAN on a real Linux kernel: vcan0, with the drive and the master as separate
`motor-twin` processes. Marked kernel_can: tools/test-kernel-can runs them in a user-mode
Linux guest (where the machine's own kernel has no CAN they skip, saying why).

The guest's clock is coarse (100 Hz kernel, one CPU): nothing here asserts how long
anything took. Waits have generous limits only so that a hung process fails the test
instead of hanging it; every assertion is on frames, counts, figures and messages.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest

from motor_twin.config import load_session
from motor_twin.runtime.hil import run_over_bus

pytestmark = pytest.mark.kernel_can

MOTOR_TWIN = str(Path(sys.executable).with_name("motor-twin"))
VCAN = ["--set", "bus.interface=socketcan", "--set", "bus.channel=vcan0"]
WAIT_S = 600.0                  # only so that a hung process fails the test; never a timing check
# The drive process in the guest answers an SDO request in ms, but a slow guest (the ptrace
# wrapper costs ~15x) has left it silent for more than canopen's 0.3 s: 5 s, as the master's
# own wait for TPDOs, is a silence no live drive there reaches; it costs nothing when answers come.
SDO_TIMEOUT = ["--set", "drive.sdo_timeout_s=5",
               # the served twin also watches the master on the wall clock; the guest has
               # stalled for longer than the default 50 ms (a live master must not look lost)
               "--set", "drive.heartbeat_timeout_ms=2000"]
DURATION_S = 0.5
SYNC_PER_RUN = round(DURATION_S * 2000) + 1          # 2 kHz, plus the master's shutdown SYNC
SDO_RX, SDO_TX, SYNC, TPDO1, RPDO1 = 0x601, 0x581, 0x080, 0x181, 0x201
SO_RCVBUFFORCE = 33            # Linux; not exported by Python's socket module
CANDUMP_LINE = re.compile(r"^\((\d+\.\d{6})\) vcan0 ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]*)( [RT])?$")


class Sniffer:
    """A second socket on vcan0 that keeps every frame in order (what candump would see),
    with a hook called on each frame in the reading thread."""

    def __init__(self, on_frame=None):
        self.bus = can.Bus(interface="socketcan", channel="vcan0")
        # a kernel socket queues a few hundred frames by default; a run has thousands
        self.bus.socket.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 8 << 20)
        self.frames: list[can.Message] = []
        self.error: BaseException | None = None
        self.on_frame = on_frame
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except can.CanError as exc:
                # The interface went down: the kernel reports ENETDOWN once, ahead of the
                # frames still queued for this socket, which the next reads return.
                self.error = exc
                continue
            if msg is None and self.error is not None:
                return                           # down, and the queue is read
            if msg is not None:
                self.frames.append(msg)
                if self.on_frame is not None:
                    self.on_frame(msg, self)

    def close(self):
        self._stop.set()
        self._thread.join(WAIT_S)
        self.bus.shutdown()

    def count(self, cob: int) -> int:
        return sum(1 for m in self.frames if m.arbitration_id == cob and not m.is_error_frame)


@contextlib.contextmanager
def drive_process(tmp_path: Path, name: str = "drive"):
    """`motor-twin drive --clock lockstep` on vcan0, with --report; the process, once ready."""
    report = tmp_path / f"{name}.json"
    proc = subprocess.Popen([MOTOR_TWIN, "drive", "--clock", "lockstep", *VCAN, "--report", str(report)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = []
        reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(WAIT_S)
        assert line and line[0].startswith("twin drive node 1 on socketcan:vcan0"), (line, proc.poll())
        proc.report_path = report
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=WAIT_S)


def stop_drive(proc) -> tuple[str, dict]:
    """SIGTERM, as a service manager stops it: it reports and exits 0."""
    proc.terminate()
    out, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, err
    return out, json.loads(proc.report_path.read_text())


def run_master(tmp_path: Path, *extra: str, name: str = "run") -> subprocess.CompletedProcess:
    """`motor-twin run --drive cia402` on vcan0 (default clock: lockstep) in its own process."""
    return subprocess.run([MOTOR_TWIN, "run", "--drive", "cia402", *VCAN, *SDO_TIMEOUT,
                           "--set", f"duration_s={DURATION_S}", "--frames", str(tmp_path / f"{name}.log"),
                           "--report", str(tmp_path / f"{name}.json"), *extra],
                          capture_output=True, text=True, timeout=WAIT_S)


_reference: dict = {}


def in_process_figures() -> dict:
    """The same session in one process, on the in-process virtual bus (what lockstep must give)."""
    if not _reference:
        s = load_session(None, [f"bus.channel=kernel_can_ref_{os.getpid()}", f"duration_s={DURATION_S}"])
        _reference.update(run_over_bus(s).report)
    return _reference


@pytest.fixture(scope="module")
def session_over_vcan0(tmp_path_factory):
    """One lockstep session with the drive and the master as two `motor-twin` processes on
    vcan0, watched by a second socket."""
    tmp = tmp_path_factory.mktemp("vcan0")
    sniffer = Sniffer()
    try:
        with drive_process(tmp) as drive:
            run = run_master(tmp)
            drive_out, drive_report = stop_drive(drive)
    finally:
        sniffer.close()
    assert run.returncode == 0, run.stderr
    return {"run": run, "report": json.loads((tmp / "run.json").read_text()), "log": tmp / "run.log",
            "drive_out": drive_out, "drive_report": drive_report, "sniffed": sniffer.frames, "tmp": tmp}


def _key(m: can.Message):
    return (m.arbitration_id, m.is_error_frame, m.is_extended_id, bytes(m.data))


HEARTBEAT = 0x701


def logged_span(logged, sniffed):
    """Where the log lies in what the second socket saw. The log's socket opens after the
    sniffer's and closes before the drive stops; outside that span only the drive's
    heartbeats (0x701) may stand, so every frame in between must be in the log."""
    keys, seen = [_key(m) for m in logged], [_key(m) for m in sniffed]
    start = seen.index(keys[0])
    end = start + len(keys)
    assert seen[start:end] == keys
    assert all(k[0] == HEARTBEAT for k in seen[:start] + seen[end:]), (seen[:start], seen[end:])
    return sniffed[start:end]


# ------------------------------------------------------------------ frames on a real kernel

def test_a_frame_reaches_every_other_socket_with_a_kernel_timestamp_and_not_its_sender():
    import time

    a = can.Bus(interface="socketcan", channel="vcan0")
    b = can.Bus(interface="socketcan", channel="vcan0")
    c = can.Bus(interface="socketcan", channel="vcan0")
    try:
        before = time.time()
        a.send(can.Message(arbitration_id=TPDO1, data=bytes(range(8)), is_extended_id=False))
        got = [bus.recv(WAIT_S) for bus in (b, c)]
        after = time.time()
        assert all(m is not None and m.arbitration_id == TPDO1 and bytes(m.data) == bytes(range(8)) for m in got)
        # one frame, one time: the kernel stamped it once for every socket (SO_TIMESTAMPNS)
        assert got[0].timestamp == got[1].timestamp and before <= got[0].timestamp <= after
        assert a.recv(0.2) is None              # python-can's default: no echo of its own frames
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_an_error_frame_reaches_a_socket_as_an_error_frame_with_its_class():
    a = can.Bus(interface="socketcan", channel="vcan0")
    b = can.Bus(interface="socketcan", channel="vcan0")
    try:
        # CAN_ERR_CRTL (0x004) with "RX error passive" (0x10 in byte 1), as a driver reports it
        a.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0])))
        msg = b.recv(WAIT_S)
        assert msg is not None and msg.is_error_frame and msg.arbitration_id == 0x004 and msg.data[1] == 0x10
    finally:
        a.shutdown()
        b.shutdown()


# ------------------------------------------------------------------ two processes, lockstep

def test_drive_and_master_as_two_processes_on_vcan0_give_the_in_process_figures(session_over_vcan0):
    here, there = in_process_figures(), session_over_vcan0["report"]
    assert there["metrics"] == here["metrics"]
    assert there["parameters"]["final"] == here["parameters"]["final"]
    f = there["drive"]["frames"]
    cyclic = ("sync", "tpdo", "rpdo", "heartbeat_out", "tpdo_missing", "emcy", "unknown")   # not the drive's wall-clock heartbeats
    assert {k: f[k] for k in cyclic} == {k: here["drive"]["frames"][k] for k in cyclic}
    assert f["sync"] == SYNC_PER_RUN and f["tpdo_missing"] == 0 and f["unknown"] == 0
    served = session_over_vcan0["drive_report"]
    assert served["ended"] == "interrupted" and served["faults"] == [] and served["frames"]["ignored"] == 0
    assert served["frames"]["sync"] == SYNC_PER_RUN and served["frames"]["rpdo"] == SYNC_PER_RUN
    assert f"{SYNC_PER_RUN} SYNC, {SYNC_PER_RUN} RPDO, {SYNC_PER_RUN} TPDO" in session_over_vcan0["drive_out"]


def test_a_second_socket_sees_every_cycle_in_lockstep_order(session_over_vcan0):
    ids = [m.arbitration_id for m in session_over_vcan0["sniffed"]]
    first = ids.index(SYNC)
    cyclic = [i for i in ids[first:] if i in (SYNC, TPDO1, RPDO1)]
    # the master waits for the TPDO before it computes: SYNC, TPDO, RPDO, cycle after cycle
    assert cyclic[:3 * (SYNC_PER_RUN - 1)] == [SYNC, TPDO1, RPDO1] * (SYNC_PER_RUN - 1)
    assert ids.count(SYNC) == SYNC_PER_RUN and ids.count(SDO_RX) == ids.count(SDO_TX) > 0


# ------------------------------------------------------------------ the frame log

def test_the_frame_log_reads_back_with_can_logreader_frame_for_frame_with_kernel_times(session_over_vcan0):
    logged = list(can.LogReader(str(session_over_vcan0["log"])))
    # nothing lost: every frame the second socket saw, in the same order (SDO, NMT, cycles)
    sniffed = logged_span(logged, session_over_vcan0["sniffed"])
    f = session_over_vcan0["report"]["drive"]["frames"]
    assert sum(m.arbitration_id == SYNC for m in logged) == f["sync"]
    assert sum(m.arbitration_id == TPDO1 for m in logged) == f["tpdo"]
    assert sum(m.arbitration_id == RPDO1 for m in logged) == f["rpdo"]
    # The log's times are the kernel's receive times (identical on both sockets, to the
    # microsecond the format keeps), not when the writer thread got to each frame.
    assert [round(m.timestamp, 6) for m in logged] == [round(m.timestamp, 6) for m in sniffed]
    assert all(a.timestamp <= b.timestamp for a, b in zip(logged, logged[1:]))


def test_the_frame_log_is_in_candump_format(session_over_vcan0):
    lines = session_over_vcan0["log"].read_text().splitlines()
    parsed = [CANDUMP_LINE.match(line) for line in lines]
    assert lines and all(parsed), [line for line, m in zip(lines, parsed) if not m][:3]
    sniffed = logged_span(list(can.LogReader(str(session_over_vcan0["log"]))), session_over_vcan0["sniffed"])
    assert [(int(m.group(2), 16), bytes.fromhex(m.group(3))) for m in parsed] == \
        [(s.arbitration_id, bytes(s.data)) for s in sniffed]


@pytest.mark.skipif(shutil.which("log2asc") is None or shutil.which("canplayer") is None,
                    reason="can-utils (log2asc, canplayer) not installed")
def test_can_utils_read_the_frame_log_and_canplayer_puts_it_back_on_vcan0(session_over_vcan0, tmp_path):
    log = session_over_vcan0["log"]
    n = len(log.read_text().splitlines())
    asc = subprocess.run(["log2asc", "-I", str(log), "vcan0"], capture_output=True, text=True, timeout=WAIT_S)
    assert asc.returncode == 0, asc.stderr
    # log2asc writes one "<time> <channel> <id> Rx|Tx d <dlc> <bytes>" line per frame
    frames = [line for line in asc.stdout.splitlines() if re.match(r"^\s*\d+\.\d+ \d+ +[0-9A-Fa-f]+x? +[RT]x", line)]
    assert len(frames) == n, asc.stdout[:500]
    # canplayer sends the log again, without its timing (-t); a socket gets it all, in order
    sniffer = Sniffer()
    try:
        play = subprocess.run(["canplayer", "-t", "-I", str(log), "vcan0=vcan0"], capture_output=True,
                              text=True, timeout=WAIT_S)
        assert play.returncode == 0, play.stderr
        replayed = list(can.LogReader(str(log)))
        _wait_for(lambda: len(sniffer.frames) >= len(replayed))
    finally:
        sniffer.close()
    assert [_key(m) for m in sniffer.frames] == [_key(m) for m in replayed]


def _wait_for(condition, step_s: float = 0.05):
    """Poll until ``condition()`` (bounded by WAIT_S only so a hang fails)."""
    import time

    end = time.monotonic() + WAIT_S
    while not condition() and time.monotonic() < end:
        time.sleep(step_s)


# ------------------------------------------------------------------ error frames, a lost bus

def test_error_frames_mid_run_are_counted_by_both_ends_and_change_nothing(tmp_path):
    """Error frames as a driver sends them (error passive, bus-off), injected while the
    session runs: the master and the drive count and ignore them; the figures stay the
    in-process ones; the frame log keeps them as error frames."""
    errors = [can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0])),
              can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8))]
    injector = can.Bus(interface="socketcan", channel="vcan0")

    def inject(msg, sniffer):
        if msg.arbitration_id == SYNC and not msg.is_error_frame and sniffer.count(SYNC) == 100:
            for e in errors:
                injector.send(e)

    sniffer = Sniffer(inject)
    try:
        with drive_process(tmp_path) as drive:
            run = run_master(tmp_path)
            _, served = stop_drive(drive)
    finally:
        sniffer.close()
        injector.shutdown()
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "run.json").read_text())
    here = in_process_figures()
    assert report["metrics"] == here["metrics"]
    assert report["drive"]["frames"]["unknown"] == len(errors)
    assert served["frames"]["ignored"] == len(errors) and served["faults"] == []
    logged = [m for m in can.LogReader(str(tmp_path / "run.log")) if m.is_error_frame]
    assert len(logged) == len(errors) == sum(m.is_error_frame for m in sniffer.frames)


@pytest.mark.skipif(os.geteuid() != 0, reason="taking vcan0 down needs root")
def test_vcan0_taken_down_mid_run_ends_both_processes_in_one_line_and_loses_no_frame(tmp_path):
    """`ip link set vcan0 down` after SYNC 200: master and drive each end with one line
    (exit 1: the run failed, the input was fine); the drive's report is written; the
    master's frame log holds every frame that was on the bus, as a second socket saw it."""
    downed = threading.Event()

    def take_down(msg, sniffer):
        if msg.arbitration_id == SYNC and not downed.is_set() and sniffer.count(SYNC) == 200:
            downed.set()
            subprocess.run(["ip", "link", "set", "vcan0", "down"], check=True, timeout=WAIT_S)

    sniffer = Sniffer(take_down)
    try:
        with drive_process(tmp_path) as drive:
            run = run_master(tmp_path, "--set", "duration_s=5.0")
            drive_out, drive_err = drive.communicate(timeout=WAIT_S)
            drive_rc = drive.returncode
    finally:
        subprocess.run(["ip", "link", "set", "vcan0", "up"], check=True, timeout=WAIT_S)
        sniffer.close()
    assert downed.is_set()
    # the master: one line, exit 1, no report of a run that did not finish
    assert run.returncode == 1, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    m = re.match(r"^motor-twin: bus socketcan:vcan0: lost after (\d+) SYNC: .*Network is down", lines[0])
    assert m, lines[0]
    master_sync = int(m.group(1))
    assert not (tmp_path / "run.json").exists()
    # the drive: its stop report on stdout and in --report, then one line, exit 1
    assert drive_rc == 1, drive_err
    dlines = drive_err.strip().splitlines()
    assert len(dlines) == 1 and re.match(r"^motor-twin: bus socketcan:vcan0: lost after \d+ SYNC: ", dlines[0]), \
        drive_err
    assert "drive stopped (bus lost)" in drive_out
    served = json.loads((tmp_path / "drive.json").read_text())
    assert served["ended"] == "bus lost" and served["bus_lost"] == dlines[0].removeprefix("motor-twin: ")
    # nothing lost: the log is every frame the second socket saw before the interface went down
    assert isinstance(sniffer.error, can.CanError) and "Network is down" in str(sniffer.error)
    logged = list(can.LogReader(str(tmp_path / "run.log")))
    logged_span(logged, sniffer.frames)
    logged_sync = sum(x.arbitration_id == SYNC for x in logged)
    # a SYNC sent as the link went down may reach the sender's count and not the sockets: one at most
    assert 200 <= logged_sync < round(5.0 * 2000)
    assert logged_sync <= master_sync <= logged_sync + 1
    assert logged_sync - 1 <= served["frames"]["sync"] <= master_sync
