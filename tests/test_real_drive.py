"""The master against a drive that is not the twin (``acme_drive``): it reads the drive's own
dictionary, refuses in one line what it must not run, and drives what it may."""

import struct

import pytest

from acme_drive import DRIVE, MASTER, NODE, PRODUCT, VENDOR, write_eds
from drivers.base import DriveFault
from drivers.protocol import profile as p


def _acme(pair_factory, tmp_path, *master, eds=None, enable=True, **variant):
    eds = eds or write_eds(tmp_path / "acme.eds", **variant)
    return pair_factory(*MASTER, f"drive.eds={eds}", *master, drive=DRIVE, drive_eds=eds, enable=enable)


def test_the_master_reads_the_drives_own_dictionary(pair_factory, tmp_path):
    pair = _acme(pair_factory, tmp_path)
    stats = pair.master.stats()
    facts = stats["drive"]
    assert facts["identity"]["vendor id"] == f"0x{VENDOR:08X}" and facts["identity"]["product code"] == f"0x{PRODUCT:08X}"
    assert facts["rated_force_N"] == 250.0                  # from 0x6076: drive.rated_force was not set
    assert facts["metres_per_unit"] == pytest.approx(1e-7) and facts["units_per_increment"] == 5.0
    assert stats["pdo"]["mode"] == "write"                  # a drive that lets the master map
    assert stats["pdo"]["tpdo"] == {"TPDO1": ["0x6041", "0x6064", "0x6077"]}
    # a command of 25 N is 100 per mille of 250 N; the motor moves in 0.5 um steps of 5 units
    x0, _ = pair.cycle(0, 25.0)
    positions = [pair.cycle(k, 25.0)[0] for k in range(1, 200)]
    assert pair.twin.applied_force_N == pytest.approx(25.0)
    assert positions[-1] > 1e-4 and all(round(x / 5e-7, 6).is_integer() for x in positions)


def test_a_static_mapping_is_kept_and_read_from_the_drive(pair_factory, tmp_path):
    pair = _acme(pair_factory, tmp_path, static=True)
    pdo = pair.master.stats()["pdo"]
    assert pdo["mode"] == "keep" and "read-only" in pdo["note"]
    assert pdo["tpdo"] == {"TPDO1": ["0x6041", "0x6064"], "TPDO2": ["0x606C", "0x6077"]}
    assert pdo["rpdo"] == {"RPDO1": ["0x6040", "0x6071"]}
    for k in range(50):
        x, f = pair.cycle(k, 25.0)
    assert f == pytest.approx(25.0) and x > 0          # force actual from TPDO2, position from TPDO1


def test_target_force_in_rpdo2_is_sent_every_cycle(pair_factory, tmp_path):
    pair = _acme(pair_factory, tmp_path, "drive.pdo=keep", target_in_rpdo2=True)
    assert pair.master.stats()["pdo"]["rpdo"] == {"RPDO1": ["0x6040"], "RPDO2": ["0x6071"]}
    pair.frames()
    for k in range(20):
        pair.cycle(k, 25.0)
    ids = [f.arbitration_id for f in pair.frames()]
    assert ids.count(0x200 + NODE) == ids.count(0x300 + NODE) == 20
    assert pair.twin.applied_force_N == pytest.approx(25.0)      # the axis is driven, not left still


@pytest.mark.parametrize("variant, setting, expect", [
    ({}, "drive.eds=TWIN", f"node {NODE} product code 0x1018:2 = 0x{PRODUCT:08X} but "),
    ({"modes": 0x80}, None, f"node {NODE} does not support cyclic synchronous torque: 0x6502 = 0x00000080"),
    ({}, "encoder.resolution=5e-7", f"node {NODE} counts position 0x6064 in units of 1e-07 m (0x60A8 = "
                                    f"0xF9010000) but encoder.resolution is 5e-07 m"),
    ({}, "drive.rated_force=100", f"node {NODE} reports rated force 0x6076 = 250 N but drive.rated_force is 100 N"),
    ({"static": True, "force_actual": False}, None, f"node {NODE}: no enabled TPDO carries 0x6077 force actual"),
])
def test_a_drive_the_master_must_not_run_is_refused_in_one_line(pair_factory, tmp_path, variant, setting, expect):
    from drivers.protocol.eds import twin_eds_path

    eds = write_eds(tmp_path / "acme.eds", **variant)
    master = [] if setting is None else [setting.replace("TWIN", twin_eds_path())]
    pair = _acme(pair_factory, tmp_path, *master, eds=eds, enable=False)
    with pytest.raises(DriveFault) as err:
        pair.master.configure()
    assert str(err.value).startswith(expect) and "\n" not in str(err.value)
    assert pair.twin.state == p.SWITCH_ON_DISABLED                # nothing was enabled


def test_a_latched_fault_is_refused_and_reset_only_when_asked(pair_factory, tmp_path):
    pair = _acme(pair_factory, tmp_path)
    pair.cycle(0, 0.0)
    pair.master.send_rpdo(p.CW_ENABLE_OPERATION, 2001, 0)       # above 0x6072 (500 N): the drive latches a fault
    with pytest.raises(DriveFault, match="0x8311"):
        pair.cycle(1, 0.0)
    pair.master.disable()
    assert pair.twin.state == p.FAULT
    again = pair.master.__class__(pair.master_bus, pair.session, pair.timing)
    again.configure()
    with pytest.raises(DriveFault) as err:
        again.enable()
    assert str(err.value).startswith(f"node {NODE} is in a latched fault: EMCY 0x8311 excess torque")
    assert "--reset-fault" in str(err.value) and pair.twin.state == p.FAULT
    again.disable()
    from dataclasses import replace

    resetting = pair.master.__class__(pair.master_bus, replace(pair.session, drive=replace(
        pair.session.drive, reset_fault=True)), pair.timing)
    resetting.configure()
    resetting.enable()
    assert pair.twin.state == p.OPERATION_ENABLED
    resetting.disable()


def test_the_masters_following_error_check_holds_without_0x607a(pair_factory, tmp_path):
    """The Acme drive has no 0x607A in its RPDO (keep): only the master watches the error."""
    pair = _acme(pair_factory, tmp_path, "drive.pdo=keep", "drive.following_error_limit=0.0005", static=True)
    with pytest.raises(DriveFault, match="following error at t = .* more than drive.following_error_limit 0.5 mm"):
        for k in range(4000):
            pair.cycle(k, 40.0, 0.0)                           # pushes away from a demand at 0
    assert 0.0005 < pair.twin.plant.position_m < 0.0005 + 0.001
    pair.master.disable()                                      # the stop path: quick stop, then off
    assert pair.twin.state == p.READY_TO_SWITCH_ON and pair.twin.applied_force_N == 0.0
    assert abs(pair.twin.plant.velocity_m_s) < 2e-3


def test_the_quick_stop_on_the_way_out_is_in_the_frame_log(pair_factory, tmp_path):
    pair = _acme(pair_factory, tmp_path)
    for k in range(300):
        pair.cycle(k, 60.0)
    assert pair.twin.plant.velocity_m_s > 0.5
    pair.frames()
    pair.master.disable()
    frames = pair.frames()
    rpdos = [struct.unpack("<Hhi", bytes(f.data))[:2] for f in frames if f.arbitration_id == 0x200 + NODE]
    assert rpdos[0] == (p.CW_QUICK_STOP, 0) and rpdos[-1] == (p.CW_SHUTDOWN, 0)
    assert set(rpdos[:-1]) == {(p.CW_QUICK_STOP, 0)}
    assert "quick stop, then switch on disabled" in pair.master.stopped_by
    assert abs(pair.twin.plant.velocity_m_s) < 2e-3            # at rest before the shutdown


def test_on_a_bus_other_than_the_in_process_one_only_the_notifier_thread_reads():
    """A second reader of one bus (the master's thread after an SDO request, beside
    canopen's notifier) hung both on a python-can-remote websocket. Only the in-process bus,
    where the answer is there before send returns, is read after a send."""
    import can

    from drivers.cia402.master import _Network
    from drivers.transport import InProcessBus

    seen = []

    class Listener(can.Listener):
        def on_message_received(self, msg):
            seen.append(msg.arbitration_id)

    for kind in ("virtual", "in-process"):
        channel = f"one_reader_{kind}"
        bus = InProcessBus(channel) if kind == "in-process" else can.Bus(interface="virtual", channel=channel)
        peer = can.Bus(interface="virtual", channel=channel)
        try:
            peer.send(can.Message(arbitration_id=0x581, data=bytes(8), is_extended_id=False))
            if kind == "virtual":
                assert bus.recv(1.0) is not None        # the frame has reached the master's queue
                peer.send(can.Message(arbitration_id=0x581, data=bytes(8), is_extended_id=False))
            net = _Network(bus, [Listener()])
            seen.clear()
            net.send_message(0x601, bytes(8))
            if kind == "virtual":
                assert seen == [] and bus.recv(1.0) is not None     # left to the notifier
            else:
                assert seen == [0x581]                              # taken at once
        finally:
            peer.shutdown()
            bus.shutdown()
