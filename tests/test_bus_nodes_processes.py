"""Several nodes across processes: ``motor-twin drive --nodes`` serves them over ``bus.interface:
tcp`` for one master in the test's process; lockstep, so no figure depends on the machine's speed."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from contextlib import ExitStack

import can
import pytest

from bus_helpers import node_sessions, run_axes, start_tcp_drive, tcp_channel
from motor_twin.runtime.drives import open_drives

CYCLES = 200


def _axes(*overrides, node_ids=(1, 2)):
    return node_sessions(node_ids, "rate_hz=1000", *overrides)


def _run(sessions, **kwargs):
    with ExitStack() as stack:
        setups = open_drives(sessions, stack)
        traces, fault = run_axes(setups, sessions, CYCLES, **kwargs)
        return traces, fault, setups


@pytest.mark.parametrize("shared", ["bus.shared_rpdo=false", "bus.shared_rpdo=true"])
def test_two_nodes_served_by_one_drive_process_give_the_in_process_figures(tmp_path, shared):
    """(With bus.shared_rpdo the master maps one RPDO for both nodes: the drive process is the same.)"""
    ch = tcp_channel()
    drive = start_tcp_drive(ch, "--nodes", "1,2", "--set", "rate_hz=1000", "--report", str(tmp_path / "drive.json"))
    try:
        there, fault, setups = _run(_axes("drive.kind=cia402", "bus.interface=tcp", f"bus.channel={ch}", shared))
        stopped = [s.drive.stopped_by for s in setups]
    finally:
        drive.send_signal(signal.SIGTERM)
        out, err = drive.communicate(timeout=60)
    assert fault is None
    assert drive.returncode == 0, err
    here, fault, _ = _run(_axes())                       # the twin nodes in this process
    assert fault is None
    assert there == here
    assert all(s.startswith("quick stop") for s in stopped), stopped
    lines = out.splitlines()            # (its first lines were read at its start)
    assert any(line.startswith("drive node 1 stopped (interrupted)") for line in lines)
    assert any(line.startswith("drive node 2 stopped (interrupted)") for line in lines)
    report = json.loads((tmp_path / "drive.json").read_text())
    assert [n["node_id"] for n in report["nodes"]] == [1, 2]
    rpdos = [n["frames"]["rpdo"] for n in report["nodes"]]
    assert rpdos[0] == rpdos[1] >= CYCLES      # each node took its command every cycle
    assert all(n["frames"]["sync"] == report["nodes"][0]["frames"]["sync"] for n in report["nodes"])


def test_one_drive_process_per_node_gives_the_same_figures():
    """``motor-twin drive`` once per node (the first is the hub): each process answers the SYNC
    when it has read it, and the master, taking each node's TPDOs by COB-ID, computes the same."""
    ch = tcp_channel()
    first = start_tcp_drive(ch, "--set", "rate_hz=1000")
    second = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", "--clock", "lockstep",
                               "--set", "rate_hz=1000", "--set", "drive.node_id=2", "--set", "bus.interface=tcp",
                               "--set", f"bus.channel={ch}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert second.stdout.readline().startswith("twin drive node 2 on tcp:")
        there, fault, _ = _run(_axes("drive.kind=cia402", "bus.interface=tcp", f"bus.channel={ch}"))
    finally:
        for proc in (second, first):            # the hub last
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=60)
    assert fault is None
    here, fault, _ = _run(_axes())
    assert there == here


def test_killing_the_drive_process_stops_every_axis_and_names_the_node():
    """The drive process is a peer of a hub that stays (as a CAN cable stays when a drive
    dies): the master's next TPDO wait names the silent node, and every axis is left safe."""
    ch = tcp_channel()
    hub = can.Bus(interface="tcp", channel=ch)
    done = threading.Event()

    def relay():                    # the hub hands frames on as it reads
        while not done.is_set():
            try:
                hub.recv(0.01)
            except can.CanError:
                return

    relaying = threading.Thread(target=relay, daemon=True)
    relaying.start()
    drive = start_tcp_drive(ch, "--nodes", "1,2", "--set", "rate_hz=1000")
    try:
        def kill_at(k):
            if k == 50:
                drive.kill()
                drive.wait(30)

        sessions = _axes("drive.kind=cia402", "bus.interface=tcp", f"bus.channel={ch}",
                         "drive.response_timeout_s=1.0")
        traces, fault, setups = _run(sessions, before_cycle=kill_at)
    finally:
        if drive.poll() is None:
            drive.kill()
        drive.communicate(timeout=30)
        done.set()
        relaying.join(5)
        hub.shutdown()
    assert fault is not None
    text = str(fault)
    assert text.startswith("node 1 sent 0 of its 1 TPDOs") and "\n" not in text
    assert len(traces[0]) == 50
    for s in setups:                    # every axis's drive left safe, each saying why it ended
        assert s.drive.stopped_by, s.drive.stopped_by
        assert not s.drive._cyclic
    assert "node 2" in setups[1].drive.stopped_by or "no TPDO" in setups[1].drive.stopped_by


def test_the_xy_stage_over_the_bus_and_across_processes_gives_one_contour_error():
    """configs/xy.yaml (two axes, 1 kHz, classic CAN): one master over the bus, the twin nodes
    here or in a ``motor-twin drive`` process, the same figures; without the bus, within the
    per-mille force quantisation of the bus."""
    from pathlib import Path

    from motor_twin.config import load_session
    from motor_twin.runtime.axes import run_axes
    from motor_twin.runtime.hil import run_axes_over_bus

    xy = Path(__file__).resolve().parent.parent / "configs" / "xy.yaml"
    short = ["duration_s=0.4"]
    here = run_axes_over_bus(load_session(xy, [*short, f"bus.channel=xy_{tcp_channel()}"])).report
    ch = tcp_channel()
    drive = subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", str(xy), "--clock", "lockstep",
                              "--set", "bus.interface=tcp", "--set", f"bus.channel={ch}", "--set", "duration_s=0.4"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert drive.stdout.readline().startswith("twin drive node 1 on tcp:")
        there = run_axes_over_bus(load_session(xy, [*short, "bus.interface=tcp", f"bus.channel={ch}",
                                                    "drive.kind=cia402"])).report
    finally:
        drive.send_signal(signal.SIGTERM)
        drive.communicate(timeout=60)
    assert here["ended"] == there["ended"] == "completed"
    assert there["contour"] == here["contour"]
    assert all(there["axes"][a]["metrics"] == here["axes"][a]["metrics"] for a in ("x", "y"))
    direct = run_axes(load_session(xy, short)).report
    assert here["contour"]["rms_m"] == pytest.approx(direct["contour"]["rms_m"], rel=0.10)
