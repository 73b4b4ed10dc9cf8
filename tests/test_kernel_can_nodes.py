"""Two nodes on a real Linux kernel's vcan0 (MTU 72): ``motor-twin drive --nodes 1,2`` serves
both in one process, one master in the test's process drives them at 2 kHz with their PDOs
in CAN FD frames, in lockstep, with each axis's figures those of the in-process bus. Marked
kernel_can: tools/test-kernel-can runs it in a user-mode Linux guest (where the machine's own
kernel has no CAN it skips, saying why). Nothing here asserts how long anything took.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from contextlib import ExitStack
from pathlib import Path

import pytest

from bus_helpers import frames_heard_on_vcan0, node_sessions, run_axes
from motor_twin.runtime.drives import open_drives

pytestmark = pytest.mark.kernel_can

MOTOR_TWIN = str(Path(sys.executable).with_name("motor-twin"))
WAIT_S = 600.0                  # only so that a hung process fails the test; never a timing check
FD = ["bus.fd=true", "bus.data_bitrate=5000000"]
# a slow guest has left a drive process silent past canopen's 0.3 s and the 50 ms consumer time
PATIENT = ["drive.sdo_timeout_s=5", "drive.heartbeat_timeout_ms=2000"]
CYCLES = 200


def _run(sessions):
    with ExitStack() as stack:
        traces, fault = run_axes(open_drives(sessions, stack), sessions, CYCLES)
    return traces, fault


def test_two_nodes_of_one_drive_process_on_vcan0_in_fd_frames_give_the_in_process_figures():
    vcan0 = ["bus.interface=socketcan", "bus.channel=vcan0"]
    with frames_heard_on_vcan0() as seen:
        sets = [a for s in (*vcan0, *FD, *PATIENT) for a in ("--set", s)]
        drive = subprocess.Popen([MOTOR_TWIN, "drive", "--clock", "lockstep", "--nodes", "1,2", *sets],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = []
            reader = threading.Thread(target=lambda: line.extend([drive.stdout.readline(),
                                                                  drive.stdout.readline()]), daemon=True)
            reader.start()
            reader.join(WAIT_S)
            assert len(line) == 2 and "node 2 on socketcan:vcan0" in line[1], (line, drive.poll())
            there, fault = _run(node_sessions((1, 2), "drive.kind=cia402", *vcan0, *FD, *PATIENT,
                                              channel_name="vcan0"))
        finally:
            drive.terminate()
            drive.communicate(timeout=WAIT_S)
    assert fault is None, fault
    here, fault = _run(node_sessions((1, 2), *FD, channel_name=f"kernel_can_nodes_{os.getpid()}"))
    assert fault is None
    assert there == here
    pdos = [m for m in seen if m.arbitration_id in (0x181, 0x182, 0x201, 0x202)]
    syncs = [i for i, m in enumerate(seen) if m.arbitration_id == 0x080]
    assert len(pdos) >= 4 * CYCLES and all(m.is_fd and m.bitrate_switch for m in pdos)
    for a, b in list(zip(syncs, syncs[1:]))[:CYCLES - 1]:        # one SYNC, then both TPDOs by COB-ID
        ids = [m.arbitration_id for m in seen[a:b]]
        assert [i for i in ids if 0x180 < i < 0x200] == [0x181, 0x182]
