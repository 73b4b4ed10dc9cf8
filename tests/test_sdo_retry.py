"""An SDO answer lost on the way back: the master asks again (drive.sdo_retries times, after
drive.sdo_timeout_s each), the set-up completes and the report counts what was asked again;
with no retries allowed the same loss ends the set-up in one line naming the object."""

import json
import struct
from contextlib import ExitStack

import pytest

from bus_helpers import channel
from drivers.base import DriveFault
from drivers.protocol import profile as p
from drivers.twin.node import TwinNode
from motor_twin.cli import main

SHORT = "drive.sdo_timeout_s=0.05"          # the lost answer costs this much wall time per try


def losing_first_answer(index: int, sub: int = 0):
    """A twin drive that carries out every SDO request but loses its first answer about
    ``index:sub`` (the request did arrive: a write is done, only its confirmation is lost)."""

    class LosesOneAnswer(TwinNode):
        lost = 0

        def send(self, can_id, data):
            if can_id == p.SDO_TX_BASE + self.node_id and not self.lost and data[0] != 0x80 \
                    and struct.unpack_from("<HB", data, 1) == (index, sub):
                type(self).lost += 1
                return
            super().send(can_id, data)

    return LosesOneAnswer


@pytest.mark.parametrize("index, what", [(p.RATED_TORQUE, "read"), (p.MODES_OF_OPERATION, "write")])
def test_an_answer_lost_once_is_asked_again_and_counted(pair_factory, index, what):
    node = losing_first_answer(index)
    pair = pair_factory(SHORT, node_class=node)
    assert node.lost == 1
    sdo = pair.master.stats()["sdo"]
    assert sdo == {"timeout_s": 0.05, "retries": 1, "retried": [f"0x{index:04X}:0"]}
    for k in range(20):
        pair.cycle(k, 10.0)
    assert pair.twin.applied_force_N == pytest.approx(10.0)


def test_without_retries_the_lost_answer_ends_the_set_up_in_one_line(pair_factory):
    pair = pair_factory(SHORT, "drive.sdo_retries=0", node_class=losing_first_answer(p.RATED_TORQUE),
                        enable=False)
    with pytest.raises(DriveFault) as err:
        pair.master.configure()
    assert str(err.value).startswith("node 1 does not answer SDO 0x6076 on virtual:")
    assert "No SDO response received" in str(err.value) and "\n" not in str(err.value)
    assert pair.twin.state == p.SWITCH_ON_DISABLED


def test_the_runs_report_and_bus_line_count_the_retry(tmp_path, capsys):
    from motor_twin.config import load_session
    from motor_twin.runtime.bus import open_bus
    from motor_twin.runtime.drives import attach_twin
    from motor_twin.runtime.timing import BusTiming

    ch = channel()
    drive_side = load_session(None, [f"bus.channel={ch}"])
    timing = BusTiming(drive_side.bus.bitrate, drive_side.bus.worst_case_stuffing)
    with ExitStack() as stack:
        bus = open_bus(drive_side.bus, True, timing)
        stack.callback(bus.shutdown)
        attach_twin(losing_first_answer(p.DEVICE_TYPE)(bus, drive_side), bus, stack)
        rc = main(["run", "--drive", "cia402", "--set", f"bus.channel={ch}", "--set", "duration_s=0.2",
                   "--set", SHORT, "--report", str(tmp_path / "r.json")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["drive"]["sdo"]["retries"] == 1 and report["drive"]["sdo"]["retried"] == ["0x1000:0"]
    assert "1 SDO request sent again (no answer within drive.sdo_timeout_s 0.05 s)" in out
