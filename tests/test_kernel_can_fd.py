"""CAN FD on a real Linux kernel: vcan0 with MTU 72 carries the PDOs in FD frames between
the drive and the master as separate `motor-twin` processes, in lockstep, with the figures
of the in-process bus; vcan1, left at MTU 16 (classical CAN only), is refused in one line.
Marked kernel_can: tools/test-kernel-can runs them in a user-mode Linux guest, which sets
both interfaces up (where the machine's own kernel has no CAN they skip, saying why).

As in tests/test_kernel_can.py, nothing here asserts how long anything took.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest

from bus_helpers import frames_heard_on_vcan0
from motor_twin.config import load_session
from motor_twin.runtime.hil import run_over_bus

pytestmark = pytest.mark.kernel_can

MOTOR_TWIN = str(Path(sys.executable).with_name("motor-twin"))
WAIT_S = 600.0                  # only so that a hung process fails the test; never a timing check
FD_4K = ["rate_hz=4000", "bus.fd=true", "bus.data_bitrate=5000000"]
DURATION_S = 0.25
# a slow guest has left a drive process silent past canopen's 0.3 s and the 50 ms consumer time
PATIENT = ["drive.sdo_timeout_s=5", "drive.heartbeat_timeout_ms=2000"]


def _sets(*settings: str) -> list[str]:
    return [a for s in settings for a in ("--set", s)]


def test_the_pdos_go_in_fd_frames_on_vcan0_across_processes_with_the_in_process_figures(tmp_path):
    vcan0 = ["bus.interface=socketcan", "bus.channel=vcan0"]
    with frames_heard_on_vcan0() as seen:
        drive = subprocess.Popen([MOTOR_TWIN, "drive", "--clock", "lockstep", *_sets(*vcan0, *FD_4K, *PATIENT)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = []
            reader = threading.Thread(target=lambda: line.append(drive.stdout.readline()), daemon=True)
            reader.start()
            reader.join(WAIT_S)
            assert line and "(CAN FD, data phase 5000000 bit/s)" in line[0], (line, drive.poll())
            run = subprocess.run([MOTOR_TWIN, "run", "--drive", "cia402", "--report", str(tmp_path / "run.json"),
                                  "--frames", str(tmp_path / "run.log"),
                                  *_sets(*vcan0, *FD_4K, *PATIENT, f"duration_s={DURATION_S}")],
                                 capture_output=True, text=True, timeout=WAIT_S)
        finally:
            drive.terminate()
            drive.communicate(timeout=WAIT_S)
    assert run.returncode == 0, run.stderr
    assert "at CAN FD 1 / 5 Mbit/s (PDOs in FD frames)" in run.stdout
    import json

    there = json.loads((tmp_path / "run.json").read_text())
    here = run_over_bus(load_session(None, [f"bus.channel=kernel_can_fd_{os.getpid()}",
                                            f"duration_s={DURATION_S}", *FD_4K])).report
    assert there["metrics"] == here["metrics"]
    assert there["parameters"]["final"] == here["parameters"]["final"]
    cycles = round(DURATION_S * 4000)
    for frames in (seen, list(can.LogReader(str(tmp_path / "run.log")))):
        pdos = [m for m in frames if m.arbitration_id in (0x181, 0x201)]
        syncs = [m for m in frames if m.arbitration_id == 0x080]
        assert len(pdos) >= 2 * cycles and all(m.is_fd and m.bitrate_switch for m in pdos)
        assert len(syncs) >= cycles and not any(m.is_fd for m in syncs)


@pytest.mark.parametrize("command", [["run"], ["drive", "--clock", "lockstep"]])
def test_an_interface_for_classical_can_only_is_refused_in_one_line(command):
    done = subprocess.run([MOTOR_TWIN, *command, *_sets("bus.interface=socketcan", "bus.channel=vcan1", *FD_4K)],
                          capture_output=True, text=True, timeout=WAIT_S)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    assert ("bus socketcan:vcan1: the interface carries classical CAN only (MTU 16), and bus.fd is true: "
            "CAN FD needs MTU 72 (vcan: ip link set vcan1 mtu 72") in done.stderr
