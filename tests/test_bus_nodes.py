"""Several nodes on one bus: one master, one SYNC per cycle, the twin serving them all, a fault
on one node stopping all axes or its own, and the bus budget of all of them together."""

from __future__ import annotations

import dataclasses
import math
from contextlib import ExitStack

import pytest

from bus_helpers import channel, node_sessions, run_axes
from drivers.protocol import profile as p
from drivers.transport import InProcessBus
from motor_twin.config import ConfigError
from motor_twin.runtime.bus_budget import check_bus_budget
from motor_twin.runtime.drives import open_drives

CYCLES = 200          # 0.2 s at 1 kHz: the default trajectory is moving throughout


def _heavier(session, factor):
    return dataclasses.replace(session, motor=dataclasses.replace(session.motor, mass=session.motor.mass * factor))


def _axes(node_ids, *overrides, **drive):
    """Axes at 1 kHz (classic CAN carries two or three of them), each a different plant."""
    sessions = node_sessions(node_ids, "rate_hz=1000", *overrides, **drive)
    return [_heavier(s, 1.0 + 0.2 * i) for i, s in enumerate(sessions)]


def _run(sessions, cycles=CYCLES, **kwargs):
    with ExitStack() as stack:
        setups = open_drives(sessions, stack, **kwargs)
        traces, fault = run_axes(setups, sessions, cycles)
        return traces, fault, setups


def _run_heard(sessions, cycles, fd=False):
    """Run the axes with a listener on their bus from the start; every frame it heard, in
    order, the run's fault and its drives."""
    sniffer = InProcessBus(sessions[0].bus.channel, fd=fd)
    try:
        _, fault, setups = _run(sessions, cycles=cycles)
        frames = []
        msg = sniffer.recv(0)
        while msg is not None:
            frames.append(msg)
            msg = sniffer.recv(0)
    finally:
        sniffer.shutdown()
    return frames, fault, setups


# three default axes load classic CAN to 87 % at 1 kHz (worst-case stuffing): 800 Hz fits
@pytest.mark.parametrize("node_ids,rate", [((1, 2), "rate_hz=1000"), ((3, 1, 2), "rate_hz=800")])
def test_each_axis_of_several_nodes_runs_as_it_runs_alone_on_the_bus(node_ids, rate):
    """Only the bus is shared: every axis's positions, forces and commands, cycle by cycle,
    are those of the same axis alone on its bus (and its own plant: the axes differ)."""
    together, fault, _ = _run(_axes(node_ids, rate))
    assert fault is None
    for i, session in enumerate(_axes(node_ids, rate)):
        alone, fault, _ = _run([dataclasses.replace(session, bus=dataclasses.replace(session.bus,
                                                                                     channel=channel()))])
        assert fault is None
        assert together[i] == alone[0], f"axis {i + 1} (node {node_ids[i]}) differs from its run alone"
    # the axes are not one axis repeated: the heavier plants track differently
    assert together[0] != together[1]


def test_one_sync_per_cycle_the_tpdos_in_cob_id_order_the_rpdos_in_axis_order():
    sessions = _axes((3, 1, 2), "rate_hz=800")
    frames, fault, setups = _run_heard(sessions, cycles=40)
    assert fault is None
    syncs = [i for i, f in enumerate(frames) if f.arbitration_id == p.SYNC_COB]
    assert len(syncs) >= 41                 # 40 cycles, then the stop's and the shutdown's
    # (after the last cycle the quick stop's RPDOs follow before the next SYNC)
    cycles = [frames[a:b] for a, b in zip(syncs, syncs[1:])][:39]
    for k, cycle in enumerate(cycles):
        ids = [f.arbitration_id for f in cycle]
        tpdos = [i for i in ids if 0x180 < i < 0x200]
        rpdos = [i for i in ids if 0x200 < i < 0x280]
        assert tpdos == [0x181, 0x182, 0x183], f"cycle {k}: {[hex(i) for i in ids]}"
        assert rpdos == [0x203, 0x201, 0x202], f"cycle {k}: {[hex(i) for i in ids]}"
        assert ids.count(p.SYNC_COB) == 1
    heartbeats = [f for f in frames if f.arbitration_id == p.HEARTBEAT_BASE + sessions[0].master.node_id]
    assert len(heartbeats) == setups[0].drive.counts["heartbeat_out"]       # one master heartbeat
    for s in setups:                        # the shared frames are no master's "unknown" ones
        assert s.drive.bus_warning() is None, s.drive.bus_warning()
    shares = [s.drive.stats() for s in setups]
    assert [s["shared_bus"]["sync_producer"] for s in shares] == [True, False, False]
    assert all(s["shared_bus"]["nodes"] == [1, 2, 3] for s in shares)
    # each node's share of the load; the first one's carries the SYNC and the master's heartbeat
    assert shares[0]["bus_load_pct"] > shares[1]["bus_load_pct"] > 0


def test_a_fault_on_node_2_quick_stops_every_axis_by_default():
    sessions = _axes((1, 2), node2={"following_error_limit": 1e-6})
    traces, fault, setups = _run(sessions)
    assert fault is not None and "node 2" in str(fault) and "following error" in str(fault)
    assert len(traces[0]) < CYCLES                     # node 1's axis stopped with it
    one = setups[0]
    assert one.drive.stopped_by.startswith("quick stop"), one.drive.stopped_by
    assert one.probe.state != "operation enabled"
    assert one.drive.fault is None                     # node 1 itself did nothing wrong


@pytest.mark.parametrize("faulty", [2, 1])
def test_with_axes_stop_own_a_fault_on_one_node_stops_only_its_own_axis(faulty):
    """As the multi-axis loop does it: the faulted node's read raises, the loop leaves that
    axis (disable) and runs the others on; the cycle quick-stops the one it left. Node 1's
    fault too, though its drive sends the SYNC."""
    sessions = _axes((1, 2), **{f"node{faulty}": {"following_error_limit": 1e-6}})
    with ExitStack() as stack:
        setups = open_drives(sessions, stack, axes_stop="own")
        traces, fault, left = run_axes(setups, sessions, CYCLES, axes_stop="own")
        healthy = 2 - faulty                           # the index of the other axis
        out = setups[faulty - 1]
        # the left axis, cycles after its fault: quick-stopped by the cycle, at rest by the end
        assert out.probe.state != "operation enabled"
        assert abs(out.probe.plant.velocity_m_s) < 2e-3
    assert fault is None
    assert len(traces[healthy]) == CYCLES              # the other ran its whole course
    assert len(traces[faulty - 1]) < CYCLES
    other = sessions[healthy]
    alone, _, _ = _run([dataclasses.replace(other, bus=dataclasses.replace(other.bus, channel=channel()))])
    assert traces[healthy] == alone[0]
    assert f"node {faulty}" in str(left[faulty - 1]) and "following error" in str(left[faulty - 1])
    assert out.drive.fault == str(left[faulty - 1]) and setups[healthy].drive.fault is None
    assert setups[healthy].drive.stopped_by and out.drive.stopped_by      # both left safe at the end


def test_two_axes_at_2_khz_are_refused_in_one_line_naming_the_load_and_the_ways_out():
    sessions = node_sessions((1, 2))
    with pytest.raises(ConfigError) as refused:
        check_bus_budget(sessions)
    text = str(refused.value)
    assert "\n" not in text
    assert "2 nodes" in text and "98.9 %" in text and "119.8 % at worst-case" in text
    assert "rate_hz 1331 or lower" in text and "CAN FD" in text
    with pytest.raises(ConfigError):                    # open_drives checks it before any bus opens
        with ExitStack() as stack:
            open_drives(sessions, stack)
    check_bus_budget(node_sessions((1, 2), "rate_hz=1000"))      # 60.3 %: fits
    check_bus_budget(node_sessions((1, 2), "bus.fd=true"))       # 57.1 %: fits
    check_bus_budget(node_sessions((1,)))                        # one axis: as before


def test_two_axes_at_2_khz_with_can_fd_run_and_their_pdos_are_fd_frames():
    frames, fault, _ = _run_heard(node_sessions((1, 2), "bus.fd=true"), cycles=20, fd=True)
    assert fault is None
    pdos = [f for f in frames if 0x180 < f.arbitration_id < 0x280]
    assert len(pdos) >= 4 * 20 and all(f.is_fd for f in pdos)


def test_the_twin_calls_before_step_once_per_sync_with_every_plant():
    sessions = _axes((1, 2))
    seen = []

    def before_step(plants):
        seen.append(tuple(plant.mass_kg for plant in plants))

    _, fault, _ = _run(sessions, cycles=10, before_step=before_step)
    assert fault is None
    masses = (sessions[0].motor.mass, sessions[1].motor.mass)
    assert len(seen) >= 10 and all(m == pytest.approx(masses) for m in seen)
    assert not math.isclose(*masses)


def test_axes_of_one_bus_need_distinct_node_ids_and_one_rate():
    with pytest.raises(ConfigError, match="both have node id 1"):
        with ExitStack() as stack:
            open_drives(node_sessions((1, 1), "rate_hz=1000"), stack)
    a, b = node_sessions((1, 2), "rate_hz=1000")
    with pytest.raises(ConfigError, match="rate_hz: axis 2 differs"):
        with ExitStack() as stack:
            open_drives([a, dataclasses.replace(b, rate_hz=500.0)], stack)


def _frames_of(sniffer):
    out = []
    msg = sniffer.recv(0)
    while msg is not None:
        out.append(msg)
        msg = sniffer.recv(0)
    return out


@pytest.mark.parametrize("node_ids,bus", [((1, 2), ["rate_hz=1000"]),
                                          ((1, 2, 3), ["bus.fd=true"])])
def test_several_axes_targets_in_one_rpdo_on_a_shared_cob_id_change_no_axis(node_ids, bus):
    """bus.shared_rpdo: one RPDO per cycle on the first node's COB-ID, 4 bytes per axis (a
    classical frame for two, a 12-byte CAN FD frame for three); each axis runs as it does with
    an RPDO of its own."""
    own, fault, _ = _run(_axes(node_ids, *bus), cycles=60)
    assert fault is None
    sessions = _axes(node_ids, *bus, "bus.shared_rpdo=true")
    sniffer = InProcessBus(sessions[0].bus.channel, fd=True)
    try:
        shared, fault, setups = _run(sessions, cycles=60)
        frames = _frames_of(sniffer)
    finally:
        sniffer.shutdown()
    assert fault is None
    assert shared == own
    syncs = [i for i, f in enumerate(frames) if f.arbitration_id == p.SYNC_COB]
    length = 8 if len(node_ids) == 2 else 12
    for a, b in list(zip(syncs, syncs[1:]))[:59]:
        rpdos = [f for f in frames[a:b] if 0x200 < f.arbitration_id < 0x280]
        assert [f.arbitration_id for f in rpdos] == [0x201] and rpdos[0].dlc == length
    assert all(s.drive.plan.rpdos[0].cob_id == 0x201 for s in setups)
    # the budget counts the one frame: two axes at 1 kHz classic 60.3 % -> 46.8 %
    if len(node_ids) == 2:
        assert check_bus_budget(sessions).worst_pct == pytest.approx(46.8, abs=0.05)


def test_a_shared_rpdo_that_no_frame_carries_is_refused_and_offered_where_it_fits():
    with pytest.raises(ConfigError) as refused:
        with ExitStack() as stack:
            open_drives(node_sessions((1, 2, 3), "rate_hz=800", "bus.shared_rpdo=true"), stack)
    assert str(refused.value) == ("bus.shared_rpdo: 3 axes need 12 bytes in one RPDO, more than a classical CAN "
                                  "frame carries (8); at most 2 axes, or bus.fd: true (up to 6)")
    with pytest.raises(ConfigError) as refused:              # 92.8 % fits the 95 % margin_pct 5 leaves
        check_bus_budget(node_sessions((1, 2), "bus.margin_pct=5"))
    assert "several axes' targets in one RPDO (bus.shared_rpdo: true: 92.8 %)" in str(refused.value)


def test_a_two_axis_realtime_run_over_the_virtual_bus_ends_in_figures_or_one_named_line(tmp_path, capsys):
    """Under a realtime clock on a busy machine cycles are missed (each holds every axis's
    last force) and the run may end in a drive fault: either way it leaves its figures, the
    clock's lateness of every cycle run, and at most one line naming the fault; never a
    traceback. Nothing here depends on how fast the machine is."""
    import json
    from pathlib import Path

    import numpy as np

    from motor_twin.cli import main
    from motor_twin.telemetry.recording import read_recording

    configs = Path(__file__).resolve().parent.parent / "configs"
    out, rrd = tmp_path / "rt.json", tmp_path / "rt.rrd"
    code = main(["run", str(configs / "xy.yaml"), "--clock", "realtime", "--set", "duration_s=0.2",
                 "--report", str(out), "--rerun", f"save={rrd}"])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert code in (0, 1), captured.err
    report = json.loads(out.read_text())
    clock = report["clock"]
    ran = clock["cycles"]
    assert ran > 0 and clock["late_max_us"] >= clock["late_p50_us"] >= 0.0
    if code == 1:                       # one line naming the axis and its node, after the figures
        last = captured.err.strip().splitlines()[-1]
        assert last.startswith("motor-twin: drive: axis ") and "node " in last, captured.err
        assert report["ended"].startswith("fault: axis ")
    if clock["missed"] > 0.01 * (ran + clock["missed"]):       # the machine is named, not the controller
        assert f"{clock['missed']} of {ran + clock['missed']} cycles missed" in captured.err
    runs = {r.label: r for r in read_recording(rrd)}
    lateness = runs["axes/x"].channels["lateness_us"]
    # every cycle's lateness beside the first axis's signals (the clock also counts the wait
    # that found the run over, or the cycle a fault ended before it was recorded)
    assert len(lateness) == len(runs["axes/x"].cycle) > 0 and ran - len(lateness) in (0, 1)
    assert np.isfinite(lateness).all()
