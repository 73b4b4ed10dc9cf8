"""Frames a real bus delivers that are not the cycle's: a foreign SYNC, a 29-bit frame on the
SYNC id, a duplicate or short TPDO, and SDO writes no session could ask for. Each is counted;
none shifts the cycle; the master says so at the end of a run in one line."""

import json
import struct

import can
import pytest
from canopen.sdo import SdoAbortedError

from drivers.base import DriveFault
from drivers.protocol import profile as p

SYNC = dict(arbitration_id=p.SYNC_COB, data=b"", is_extended_id=False)


def _loop(pair, cycles, inject=None, gain=2000.0):
    """A P loop through the master: the positions it read; ``inject(k)`` runs between the
    SYNC (read) and the RPDO (write) of cycle k, where the issue measured the shift."""
    xs = []
    for k in range(cycles):
        pair.now_s = k * pair.ts
        x, _ = pair.master.read(k * pair.ts)
        if inject is not None:
            inject(k)
        pair.master.write(gain * (0.001 - x))
        xs.append(x)
    return xs


def test_a_foreign_sync_before_the_rpdo_leaves_the_lockstep_twin_on_the_masters_cycle(pair_factory):
    clean = pair_factory()
    reference = _loop(clean, 300)
    pair = pair_factory()

    def inject(k):
        if k == 100:
            pair.sniffer.send(can.Message(**SYNC))       # a second SYNC producer on the bus

    xs = _loop(pair, 300, inject)
    assert xs == reference                               # not one cycle behind, ever
    assert pair.twin.plant.t_s == clean.twin.plant.t_s
    assert pair.twin.counts["foreign_sync"] == 1 and pair.twin.counts["sync"] == clean.twin.counts["sync"]
    assert pair.master.counts["foreign_sync"] == 1
    assert "1 foreign SYNC" in pair.master.bus_warning()
    assert clean.master.bus_warning() is None


def test_a_29_bit_frame_with_the_sync_id_is_not_a_sync(pair_factory):
    clean = pair_factory()
    reference = _loop(clean, 200)
    pair = pair_factory()

    def inject(k):
        if k == 50:
            pair.sniffer.send(can.Message(arbitration_id=p.SYNC_COB, data=b"", is_extended_id=True))

    assert _loop(pair, 200, inject) == reference
    assert pair.twin.counts["ignored"] == clean.twin.counts["ignored"] + 1
    assert pair.master.counts["unknown"] == 1 and "1 unknown" in pair.master.bus_warning()


def test_a_drive_that_answers_a_foreign_sync_costs_the_master_one_cycle_never_the_rest(pair_factory):
    """Over a real bus in lockstep the twin cannot tell a foreign SYNC by its time (a master
    as fast as it can): it answers it. The master takes its answer for a duplicate and reads
    every later cycle's own TPDO, not the one before."""
    pair = pair_factory()
    pair.twin._cycle_times = False                       # as served from a real bus
    seen = []

    def inject(k):
        if k == 100:
            pair.sniffer.send(can.Message(**SYNC))

    for k in range(200):
        pair.now_s = k * pair.ts
        x, _ = pair.master.read(k * pair.ts)
        seen.append((pair.master._position_inc, pair.twin.obj[(p.POSITION_ACTUAL, 0)]))
        inject(k)
        pair.master.write(2000.0 * (0.001 - x))
    assert all(read == sent for read, sent in seen)      # what the drive sent at this SYNC
    assert pair.master.counts["duplicate_tpdo"] == 1 and pair.master.counts["late_tpdo"] == 0
    assert "1 foreign SYNC, 1 duplicate TPDO" in pair.master.bus_warning()


def test_a_tpdo_of_the_wrong_length_is_counted_and_named_in_one_line(pair_factory):
    pair = pair_factory("drive.response_timeout_s=0.2")
    _loop(pair, 5)
    tpdo = pair.twin.pdo.tpdos[0]

    class Short:                                         # the drive's mapping changed under us
        cob_id = tpdo.cob_id

        def pack(self, values):
            return b"\x27\x02\x00"
    pair.twin.pdo.tpdos[0] = Short()
    with pytest.raises(DriveFault) as err:
        pair.master.read(5 * pair.ts)
    text = str(err.value)
    assert "\n" not in text and f"TPDO 0x{tpdo.cob_id:03X} came with 3 bytes where its mapping has 8" in text
    assert pair.master.counts["malformed"] == 1 and pair.master.counts["late_tpdo"] == 0


def test_a_short_tpdo_waiting_before_the_sync_is_malformed_not_a_duplicate(pair_factory):
    pair = pair_factory()
    _loop(pair, 3)
    pair.sniffer.send(can.Message(arbitration_id=0x181, data=b"\x27", is_extended_id=False))
    _loop(pair, 3)
    assert pair.master.counts["malformed"] == 1 and pair.master.counts["duplicate_tpdo"] == 0


def _abort_code(exc_info) -> int:
    cause = exc_info.value.__cause__
    assert isinstance(cause, SdoAbortedError), exc_info.value
    return cause.code


@pytest.mark.parametrize("index, sub, value, code", [
    (0x2000, 0, 0, 0x06090032),             # watchdog 0 cycles: drive.watchdog_cycles >= 1
    (0x2000, 0, 10001, 0x06090031),         # ... <= 10000
    (0x1006, 0, 1, 0x08000022),             # the cycle period while operational
    (0x6065, 0, 0, 0x06090032),             # following window 0: drive.following_error_limit > 0
    (0x6007, 0, 7, 0x06090030),             # abort connection option: 0-3
    (0x605A, 0, 4, 0x06090030),             # quick stop option: 0-3, 5-7
    (0x1016, 1, 0 << 16 | 50, 0x06090030),  # a heartbeat to watch from node 0
    (0x607D, 1, 2**31 - 1, 0x06090036),     # min position limit above the max
])
def test_an_sdo_write_outside_what_a_session_allows_is_aborted_and_the_value_kept(pair_factory, index, sub,
                                                                                  value, code):
    pair = pair_factory()
    before = pair.master.sdo_read(index, sub)
    with pytest.raises(DriveFault) as err:
        pair.master.sdo_write(index, sub, value)
    assert _abort_code(err) == code
    assert pair.master.sdo_read(index, sub) == before
    _loop(pair, 3)                          # and the drive runs on as before
    assert pair.twin.state == p.OPERATION_ENABLED


def test_the_cycle_period_may_change_while_not_operational(pair_factory):
    pair = pair_factory()
    pair.master.nmt(p.NMT_PREOP)
    pair.master.sdo_write(0x1006, 0, 1000)
    assert pair.master.sdo_read(0x1006) == 1000


def test_a_run_with_a_foreign_sync_warns_in_one_line_and_gives_the_clean_figures(tmp_path, capsys, monkeypatch):
    from drivers.cia402.master import Cia402Drive
    from motor_twin.cli import main

    def run(name, inject):
        report = tmp_path / f"{name}.json"
        channel = f"frames_{name}"
        if inject:
            write, calls = Cia402Drive.write, [0]
            sniffer = can.Bus(interface="virtual", channel=channel)

            def write_and_inject(self, *args):
                calls[0] += 1
                if calls[0] == 300:
                    sniffer.send(can.Message(**SYNC))
                return write(self, *args)
            monkeypatch.setattr(Cia402Drive, "write", write_and_inject)
        rc = main(["run", "--set", "duration_s=0.5", "--set", f"bus.channel={channel}", "--report", str(report)])
        monkeypatch.undo()
        if inject:
            sniffer.shutdown()
        assert rc == 0
        return json.loads(report.read_text()), capsys.readouterr().err

    clean, clean_err = run("clean", False)
    hit, err = run("hit", True)
    assert "warning" not in clean_err
    lines = [line for line in err.splitlines() if "foreign SYNC" in line]
    assert len(lines) == 1 and lines[0].startswith("motor-twin: warning: node 1 on virtual:frames_hit")
    assert hit["metrics"] == clean["metrics"]
    assert hit["drive"]["frames"]["foreign_sync"] == 1 and hit["drive"]["twin"]["frames"]["foreign_sync"] == 1


@pytest.mark.parametrize("cob, data", [(0x581, b"\x43"), (0x081, b"\x10\x82")])
def test_a_short_sdo_response_or_emcy_is_dropped_and_counted_never_a_struct_error(pair_factory, cob, data):
    pair = pair_factory()
    pair.sniffer.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
    assert pair.master.sdo_read(p.DEVICE_TYPE) == 0x00020192          # the twin's device type (its EDS)
    assert pair.master.stats()["frames"]["malformed"] == 1
