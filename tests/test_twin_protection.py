"""The twin's protections, fault reaction and fault reset, and bad frames: counted, never a crash."""

import copy
import struct

import can
import pytest
from hypothesis import given, settings, strategies as st

from drivers.base import DriveFault
from drivers.protocol import profile as p
from drivers.protocol.state_machine import next_state


def _remap_rpdo1(master, entries) -> int:
    """CiA 301 mapping procedure for RPDO1 by SDO (disable, clear, fill, count, enable): its COB-ID."""
    cob = 0x200 + master.node_id
    master.sdo_write(p.RPDO_COMM, 1, cob | 0x80000000)
    master.sdo_write(p.RPDO_MAP, 0, 0)
    for i, (index, bits) in enumerate(entries, 1):
        master.sdo_write(p.RPDO_MAP, i, index << 16 | bits)
    master.sdo_write(p.RPDO_MAP, 0, len(entries))
    master.sdo_write(p.RPDO_COMM, 1, cob)
    return cob


def _three_cycles_at(pair, force_N: float) -> float:
    """Cycles 0-2 with ``force_N`` commanded; the twin's plant time after them."""
    for k in (0, 1, 2):
        pair.cycle(k, force_N)
    return pair.twin.plant.t_s


def _emcy_codes(frames):
    return [struct.unpack_from("<H", f.data)[0] for f in frames if f.arbitration_id == 0x81]


@pytest.mark.parametrize("cycles", [1, 5, 20])
def test_rpdo_watchdog_trips_after_the_configured_cycles_when_the_controller_stops(pair_factory, cycles):
    pair = pair_factory(f"drive.watchdog_cycles={cycles}")
    m, ts = pair.master, pair.ts
    for k in range(10):
        m.read(k * ts)
        m.write(3.0)
    faulted_at = None
    for k in range(10, 10 + cycles + 3):          # the controller stops writing; SYNC goes on
        try:
            m.read(k * ts)
        except DriveFault as exc:
            faulted_at, text = k, str(exc)
            break
    assert faulted_at == 10 + cycles               # the last RPDO (cycle 9) was used at SYNC 10
    assert "EMCY 0x8250 RPDO timeout" in text
    assert _emcy_codes(pair.frames()) == [p.EMCY_RPDO_TIMEOUT]
    assert pair.twin.state == p.FAULT and pair.twin.applied_force_N == 0.0


def test_sync_watchdog_of_a_realtime_drive_trips_when_sync_stops(pair_factory):
    pair = pair_factory("drive.watchdog_cycles=5", lockstep=False)
    ts, twin = pair.ts, pair.twin
    for k in range(3):
        pair.cycle(k, 1.0)
    last_sync = 2 * ts
    twin.tick(last_sync + 4.99 * ts)               # within the tolerance: still fine
    assert twin.state == p.OPERATION_ENABLED
    twin.tick(last_sync + 5.01 * ts)
    assert twin.state == p.FAULT and twin.faults[-1][1] == p.EMCY_SYNC_LOST


def test_a_lockstep_drive_never_faults_on_wall_time(pair_factory):
    """In lockstep only SYNCs move the drive: a master that takes long between two SYNCs
    (another process on a loaded machine) is not a lost SYNC."""
    pair = pair_factory("drive.watchdog_cycles=5")
    for k in range(3):
        pair.cycle(k, 1.0)
    pair.twin.tick(1e6)
    t_before = pair.twin.plant.t_s
    pair.cycle(3, 1.0)
    assert pair.twin.state == p.OPERATION_ENABLED and pair.twin.faults == []
    assert pair.twin.plant.t_s == pytest.approx(t_before + pair.ts)


def test_following_error_faults_and_zeroes_the_force(pair_factory):
    pair = pair_factory("drive.following_error_limit=0.0005")
    m, ts = pair.master, pair.ts
    with pytest.raises(DriveFault, match="0x8611 following error"):
        for k in range(2000):
            m.read(k * ts)
            m.write(40.0, 0.0)                     # pushes away from a demand that stays at 0
    x = pair.twin.plant.position_m
    assert 0.0005 < x < 0.0005 + 0.001             # tripped within a cycle of crossing the window
    assert pair.twin.applied_force_N == 0.0


def test_position_limit_faults(pair_factory):
    pair = pair_factory("drive.position_limits=[-0.002, 0.002]", "drive.following_error_limit=1.0")
    m, ts = pair.master, pair.ts
    with pytest.raises(DriveFault, match="0x8612 position limit"):
        for k in range(4000):
            x, _ = m.read(k * ts)
            m.write(-30.0, x)
    assert pair.twin.plant.position_m < -0.002


def test_target_above_max_force_faults_and_fault_reset_recovers(pair_factory):
    pair = pair_factory()
    m, ts, twin = pair.master, pair.ts, pair.twin
    m.read(0.0)
    m.send_rpdo(0x0F, 5001, 0)                    # max force 0x6072 is 5000 per mille (500 N)
    with pytest.raises(DriveFault, match="0x8311"):
        m.read(ts)
    m.send_rpdo(0x80, 0, 0)                       # fault reset: rising edge of bit 7
    m.send_sync(m.t0_s + 2 * ts)                  # SYNCs on the master's time line (lockstep)
    assert twin.state == p.SWITCH_ON_DISABLED and twin.object_value(p.ERROR_CODE) == 0
    assert _emcy_codes(pair.frames()) == [p.EMCY_EXCESS_FORCE, p.EMCY_NO_ERROR]


def _moving(pair, cycles=400, force_N=60.0):
    """The axis pushed for ``cycles``: it moves (m/s) when they end."""
    for k in range(cycles):
        pair.cycle(k, force_N)
    assert pair.twin.plant.velocity_m_s > 0.5
    return cycles


def test_quick_stop_brakes_the_axis_to_rest_then_switches_off(pair_factory):
    """Controlword quick stop in CST (0x605A = 2, the default): the drive brakes with its
    own velocity loop, at most the max force, to rest; then switch on disabled."""
    pair = pair_factory()
    m, twin = pair.master, pair.twin
    k = _moving(pair)
    v0 = twin.plant.velocity_m_s
    m.send_rpdo(p.CW_QUICK_STOP, 0, 0)
    states, forces = [], []
    for i in range(200):
        pair.now_s = (k + i) * pair.ts
        m.send_sync(m.t0_s + pair.now_s)
        states.append(twin.state)
        forces.append(twin.applied_force_N)
    assert states[0] == p.QUICK_STOP_ACTIVE and states[-1] == p.SWITCH_ON_DISABLED
    assert -500.0 <= min(forces) < -100.0 and max(forces) <= 0.0       # it brakes, never pushes
    assert abs(twin.plant.velocity_m_s) < 0.01 * v0
    at_rest = states.index(p.SWITCH_ON_DISABLED)
    full_braking_cycles = v0 / (500.0 / twin.plant.mass_kg) / pair.ts   # at the 500 N max force
    assert full_braking_cycles < at_rest < full_braking_cycles + 20      # then the velocity loop settles
    assert forces[at_rest:] == [0.0] * (200 - at_rest)


def test_a_quick_stop_that_holds_stays_active_until_enable_resumes(pair_factory):
    pair = pair_factory()
    m, twin = pair.master, pair.twin
    m.sdo_write(p.QUICK_STOP_OPTION, 0, 6)          # stop, then stay in quick stop active
    k = _moving(pair)
    m.send_rpdo(p.CW_QUICK_STOP, 0, 0)
    for i in range(100):
        m.send_sync(m.t0_s + (k + i) * pair.ts)
    assert twin.state == p.QUICK_STOP_ACTIVE and abs(twin.plant.velocity_m_s) < 1e-3
    m.send_rpdo(p.CW_ENABLE_OPERATION, 200, twin.plant.encoder_counts())   # transition 16, no following error
    m.send_sync(m.t0_s + (k + 100) * pair.ts)
    assert twin.state == p.OPERATION_ENABLED and twin.applied_force_N == pytest.approx(20.0)


def test_a_drive_that_loses_the_masters_heartbeat_quick_stops_by_itself(pair_factory):
    """The master writes 0x1016 (its heartbeat, 50 ms) and 0x6007 = 3. When the heartbeat
    stops (the master died), the realtime drive sends EMCY 0x8130 at the consumer's time
    and quick-stops the axis to rest, with no SYNC and no master."""
    pair = pair_factory("drive.watchdog_cycles=10000", lockstep=False)
    twin = pair.twin
    k = _moving(pair)
    last_heartbeat_s = max(i for i in range(k) if i % 20 == 0) * pair.ts   # every 10 ms of cycle time
    for i in range(1, 400):                          # the serve loop's ticks, 1 ms apart, no frames
        twin.tick((k - 1) * pair.ts + i * 1e-3)
    assert twin.heartbeat_losses == [(pytest.approx(last_heartbeat_s + 0.050), 127)]
    assert p.EMCY_HEARTBEAT in _emcy_codes(pair.frames())
    assert twin.state == p.SWITCH_ON_DISABLED and twin.applied_force_N == 0.0
    # braked to rest in wall time (switched off at one increment per cycle, 2 mm/s); what is
    # left is the smooth friction model's creep under the 5 N offset, about 1.1 mm/s
    assert abs(twin.plant.velocity_m_s) < 2e-3
    assert twin.object_value(p.TORQUE_ACTUAL) == 0


def test_a_master_that_says_goodbye_is_not_a_lost_master(pair_factory):
    pair = pair_factory(lockstep=False)
    for k in range(100):
        pair.cycle(k, 0.0)
    pair.master.disable()                            # shutdown, NMT pre-operational
    for i in range(1, 200):
        pair.twin.tick(100 * pair.ts + i * 1e-3)
    assert pair.twin.heartbeat_losses == [] and p.EMCY_HEARTBEAT not in _emcy_codes(pair.frames())


def test_nmt_stop_while_enabled_disables_the_drive(pair_factory):
    pair = pair_factory()
    pair.master.read(0.0)
    pair.master.write(50.0)
    pair.master.nmt(p.NMT_STOP)
    assert pair.twin.nmt_state == p.NMT_STOPPED
    assert pair.twin.state == p.SWITCH_ON_DISABLED and pair.twin.applied_force_N == 0.0


def test_clean_disable_leaves_the_drive_switched_off(pair_factory):
    pair = pair_factory()
    pair.master.read(0.0)
    pair.master.write(50.0)
    pair.master.disable()
    assert pair.twin.state == p.READY_TO_SWITCH_ON and pair.twin.nmt_state == p.NMT_PRE_OPERATIONAL
    assert pair.twin.applied_force_N == 0.0


@pytest.mark.parametrize("state, cw, prev, expected", [
    (p.SWITCH_ON_DISABLED, 0x06, 0, p.READY_TO_SWITCH_ON),
    (p.SWITCH_ON_DISABLED, 0x0F, 0, p.SWITCH_ON_DISABLED),
    (p.READY_TO_SWITCH_ON, 0x0F, 0x06, p.OPERATION_ENABLED),
    (p.OPERATION_ENABLED, 0x06, 0x0F, p.READY_TO_SWITCH_ON),
    (p.OPERATION_ENABLED, 0x00, 0x0F, p.SWITCH_ON_DISABLED),
    (p.QUICK_STOP_ACTIVE, 0x00, 0x02, p.SWITCH_ON_DISABLED),
    (p.FAULT, 0x80, 0x80, p.FAULT),                 # no edge: no reset
    (p.FAULT, 0x80, 0x00, p.SWITCH_ON_DISABLED),
    (p.FAULT, 0x0F, 0x00, p.FAULT),
])
def test_state_machine_transitions(state, cw, prev, expected):
    assert next_state(state, cw, prev) == expected


def test_bad_frames_are_counted_and_answered_never_a_crash(pair_factory):
    pair = pair_factory()
    m, twin, bus = pair.master, pair.twin, pair.master_bus
    m.read(0.0)
    m.write(1.0)
    before = dict(twin.counts)
    bus.send(can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False))      # unknown
    bus.send(can.Message(arbitration_id=0x201, data=b"\x0f\x00\x01", is_extended_id=False))  # short RPDO
    bus.send(can.Message(arbitration_id=0x601, data=b"\x40\x00\x10", is_extended_id=False))  # short SDO
    bus.send(can.Message(arbitration_id=0x601, data=b"\xe0" + bytes(7), is_extended_id=False))  # bad ccs
    bus.send(can.Message(arbitration_id=0x000, data=b"\x01", is_extended_id=False))        # short NMT
    replies = [f for f in pair.frames() if f.arbitration_id in (0x81, 0x581)]
    assert twin.counts["ignored"] == before["ignored"] + 1
    assert twin.counts["malformed"] == before["malformed"] + 3
    assert struct.unpack_from("<H", replies[0].data)[0] == p.EMCY_PDO_LENGTH
    assert [r.data[0] for r in replies[1:]] == [0x80, 0x80]         # SDO aborts
    assert struct.unpack_from("<I", replies[2].data, 4)[0] == 0x05040001
    assert twin.state == p.OPERATION_ENABLED                       # a bad frame is not a fault


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8)), max_size=20))
def test_random_frames_never_crash_the_twin(frames):
    pair = test_random_frames_never_crash_the_twin.pair
    for cob, data in frames:
        pair.twin.handle(can.Message(arbitration_id=cob, data=data, is_extended_id=False, timestamp=0.0))
    pair.frames()
    # whatever came, the node still answers: a reset, then its boot-up and an SDO upload of 0x1000
    pair.twin.handle(can.Message(arbitration_id=0x000, data=b"\x81\x01", is_extended_id=False))
    pair.twin.handle(can.Message(arbitration_id=0x601, data=b"\x40\x00\x10\x00" + bytes(4),
                                 is_extended_id=False))
    replies = [(f.arbitration_id, bytes(f.data)) for f in pair.frames()]
    assert replies == [(0x701, b"\x00"), (0x581, b"\x43\x00\x10\x00" + (0x00020192).to_bytes(4, "little"))]


@pytest.fixture(autouse=True, scope="module")
def _fuzz_pair():
    from bus_helpers import Pair

    pair = Pair()
    test_random_frames_never_crash_the_twin.pair = pair
    yield
    pair.close()


def test_a_skipped_sync_still_advances_a_realtime_motor_by_the_time_that_passed(pair_factory):
    """Realtime skips late cycles: the twin lives through the skipped periods (force held)."""
    pair = pair_factory(lockstep=False)
    t_before = _three_cycles_at(pair, 20.0)
    pair.cycle(5, 20.0)                             # cycles 3 and 4 skipped by the master
    assert pair.twin.plant.t_s == pytest.approx(t_before + 3 * pair.ts)
    assert pair.twin.plant.applied_force_N == pytest.approx(20.0, abs=0.1)


def test_a_skipped_sync_is_one_period_for_a_lockstep_motor(pair_factory):
    """Lockstep: one SYNC, one period, whatever the SYNC's time says."""
    pair = pair_factory()
    t_before = _three_cycles_at(pair, 20.0)
    pair.cycle(5, 20.0)
    assert pair.twin.plant.t_s == pytest.approx(t_before + pair.ts)


def test_a_master_stall_longer_than_the_watchdog_faults_and_the_motor_lives_through_it(pair_factory):
    """In-process nothing calls tick() while the master stalls: the late SYNC finds the gap.
    The drive held the force until its watchdog fired, faulted, and the motor coasted on."""
    pair = pair_factory("drive.watchdog_cycles=5", lockstep=False)
    ts, twin = pair.ts, pair.twin
    t_before = _three_cycles_at(pair, 20.0)
    reference = copy.deepcopy(twin.plant)           # 5 periods at the held 20 N, then 5 coasting
    for force in [20.0] * 5 + [0.0] * 5:
        reference.advance(force, ts)
    with pytest.raises(DriveFault, match="0x8100 SYNC lost"):
        pair.cycle(12, 0.0)                         # 10 periods without SYNC: 5 over the watchdog
    assert twin.plant.t_s == pytest.approx(t_before + 10 * ts)
    assert (twin.plant.position_m, twin.plant.velocity_m_s) == (reference.position_m, reference.velocity_m_s)
    assert twin.faults[-1][0] == pytest.approx(2 * ts + 5 * ts)       # when its watchdog fired
    assert twin.applied_force_N == 0.0


def test_a_drive_enabled_after_a_pause_in_sync_does_not_fault_on_its_first_sync(pair_factory):
    pair = pair_factory("drive.watchdog_cycles=5", enable=False, lockstep=False)
    m, twin = pair.master, pair.twin
    m.configure()
    m.nmt(p.NMT_START)
    pair.now_s = 0.001
    m.send_sync(0.001)                             # SYNCs while the drive is not enabled ...
    for cw in (p.CW_SHUTDOWN, p.CW_SWITCH_ON, p.CW_ENABLE_OPERATION):
        m.sdo_write(p.CONTROLWORD, 0, cw)         # ... then enabled by SDO, a second later
    pair.now_s = 1.001
    m.send_sync(1.001)
    assert twin.state == p.OPERATION_ENABLED and twin.faults == []


def test_serving_alone_the_twin_lives_through_the_held_force_time_before_its_watchdog_fires(pair_factory):
    pair = pair_factory("drive.watchdog_cycles=5", lockstep=False)
    ts, twin = pair.ts, pair.twin
    t_before = _three_cycles_at(pair, 20.0)
    twin.tick(2 * ts + 5.5 * ts)                   # what serve() does while no SYNC comes
    assert twin.state == p.FAULT and twin.faults[-1][1] == p.EMCY_SYNC_LOST
    assert twin.plant.t_s == pytest.approx(t_before + 5 * ts)


def test_in_process_drive_lives_through_skipped_cycles_like_the_twin():
    from drivers.direct import DirectDrive
    from motor_twin.config import load_session
    from motor_twin.runtime.clock import LockstepClock
    from motor_twin.runtime.drives import build_plant
    from motor_twin.runtime.session import run_session

    class SkippingClock(LockstepClock):           # a realtime clock that missed cycles 100-105
        def wait(self, k):
            return 106 if k == 100 else k

    session = load_session(None, ["duration_s=1.0"])
    plain = run_session(session).report
    plant = build_plant(session)
    drive = DirectDrive(plant, session.period_s)
    skipped = run_session(session, drive=drive, clock=SkippingClock()).report
    assert plant.t_s == pytest.approx(session.duration_s - session.period_s)   # no time lost
    assert skipped["metrics"]["e_max_m"] < plain["metrics"]["e_max_m"] + 20e-6   # a hiccup, not a jump
    # a stall beyond the watchdog ends the run, as the twin's SYNC watchdog would
    plant = build_plant(session)
    with pytest.raises(DriveFault, match="no cycle for 7 periods \\(6 missed\\) .* more than drive.watchdog_cycles \\(5\\)"):
        run_session(session, drive=DirectDrive(plant, session.period_s, watchdog_cycles=5),
                    clock=SkippingClock())


def test_settings_written_by_sdo_while_enabled_act_from_the_next_sync(pair_factory):
    pair = pair_factory()
    m, ts, twin = pair.master, pair.ts, pair.twin
    m.read(0.0)
    m.write(20.0)
    m.read(ts)
    assert twin.applied_force_N == pytest.approx(20.0)
    assert twin.object_value(p.STATUSWORD) & p.SW_TARGET_USED
    m.sdo_write(p.MODES_OF_OPERATION, 0, 0)           # no mode: the drive holds no force
    m.write(20.0)
    m.read(2 * ts)
    assert twin.applied_force_N == 0.0 and not twin.object_value(p.STATUSWORD) & p.SW_TARGET_USED
    m.sdo_write(p.MODES_OF_OPERATION, 0, p.MODE_CST)
    m.sdo_write(p.MAX_TORQUE, 0, 100)                 # 10 N: the 20 N command is now too much
    m.write(20.0)
    with pytest.raises(DriveFault, match="0x8311"):
        m.read(3 * ts)


def test_a_setting_mapped_into_the_rpdo_acts_in_the_same_cycle(pair_factory):
    """RPDO1 remapped (CiA 301 procedure, by SDO) to controlword, target force and max force
    0x6072: the max force it carries is the one the protection checks at that SYNC."""
    pair = pair_factory()
    m, ts, twin = pair.master, pair.ts, pair.twin
    cob = _remap_rpdo1(m, [(p.CONTROLWORD, 16), (p.TARGET_TORQUE, 16), (p.MAX_TORQUE, 16)])

    def cycle(k, target, max_permille):
        m.bus.send(can.Message(arbitration_id=cob, data=struct.pack("<HhH", 0x0F, target, max_permille),
                               is_extended_id=False, timestamp=1.0 + k * ts))
        m.bus.send(can.Message(arbitration_id=p.SYNC_COB, data=b"", is_extended_id=False,
                               timestamp=1.0 + k * ts + 1e-4))

    cycle(1, 200, 5000)
    assert twin.state == p.OPERATION_ENABLED and twin.applied_force_N == pytest.approx(20.0)
    cycle(2, 200, 100)
    assert twin.state == p.FAULT
    assert _emcy_codes(pair.frames())[-1] == p.EMCY_EXCESS_FORCE


def test_an_enabled_tpdo_with_nothing_mapped_is_sent_empty_never_a_crash(pair_factory):
    pair = pair_factory()
    m, ts = pair.master, pair.ts
    cob = 0x280 + 1                                        # TPDO2 of node 1
    m.sdo_write(p.TPDO_COMM + 1, 1, cob | 0x80000000)
    m.sdo_write(p.TPDO_MAP + 1, 0, 0)
    m.sdo_write(p.TPDO_COMM + 1, 2, 1)
    m.sdo_write(p.TPDO_COMM + 1, 1, cob)
    m.read(0.0)
    m.write(5.0)
    m.read(ts)
    empty = [f for f in pair.frames() if f.arbitration_id == cob]
    assert len(empty) == 2 and all(f.dlc == 0 for f in empty)


def test_an_sdo_write_keeps_the_internal_limit_bit_of_the_last_sync(pair_factory):
    pair = pair_factory("motor.force_limit=5.0")
    m, ts, twin = pair.master, pair.ts, pair.twin
    m.sdo_write(p.MAX_TORQUE, 0, 5000)                    # the drive allows 500 N ...
    m.read(0.0)
    m.send_rpdo(p.CW_ENABLE_OPERATION, 200, 0)            # ... the motor only 5 N: limited
    m.read(ts)
    m.send_rpdo(p.CW_ENABLE_OPERATION, 200, 0)
    m.read(2 * ts)
    assert twin.object_value(p.STATUSWORD) & p.SW_INTERNAL_LIMIT
    m.sdo_write(p.HEARTBEAT_TIME, 0, 0)
    assert twin.object_value(p.STATUSWORD) & p.SW_INTERNAL_LIMIT


def test_a_mode_the_drive_does_not_have_sent_by_rpdo_is_dropped_and_counted(pair_factory):
    pair = pair_factory()
    m, ts, twin = pair.master, pair.ts, pair.twin
    cob = _remap_rpdo1(m, [(p.CONTROLWORD, 16), (p.TARGET_TORQUE, 16), (p.MODES_OF_OPERATION, 8)])
    for k, mode in ((1, 7), (2, 0)):
        m.bus.send(can.Message(arbitration_id=cob, data=struct.pack("<Hhb", 0x0F, 200, mode),
                               is_extended_id=False, timestamp=1.0 + k * ts))
        m.send_sync(1.0 + k * ts + 1e-4)           # on a time line after the remapping's frames
        if mode == 7:                                      # not a mode of this drive: CST stays
            assert twin.object_value(p.MODES_OF_OPERATION) == twin.object_value(p.MODES_DISPLAY) == p.MODE_CST
            assert twin.applied_force_N == pytest.approx(20.0) and twin.counts["malformed"] == 1
        else:                                              # mode 0: no mode, no force
            assert twin.object_value(p.MODES_DISPLAY) == 0 and twin.applied_force_N == 0.0


def test_a_lockstep_quick_stop_ends_at_once_when_the_drive_stops_answering(pair_factory):
    """A drive that left NMT operational mid-move (a lockstep drive that took its master for
    lost, say) sends no TPDO: the master's quick stop on the way out waits
    drive.response_timeout_s once, says why, and goes on to shut down -- not that wait again
    for each of the stop's cycles (2 s of them: 4000 here)."""
    pair = pair_factory("drive.response_timeout_s=0.05")
    _moving(pair)
    pair.master.nmt(p.NMT_PREOP)                    # the drive stops sending PDOs
    pair.master.disable()
    stopped = pair.master.stopped_by
    assert stopped.startswith("quick stop, then no TPDO within drive.response_timeout_s 0.05 s"), stopped
    assert pair.master.counts["sync"] == 400 + 1 + 1  # the run's, the stop's one, the shutdown's
