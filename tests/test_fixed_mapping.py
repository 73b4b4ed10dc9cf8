"""A drive whose PDO mapping is fixed though its EDS says nothing of it: the master reads
the mapping the drive refused to change and runs with it when it carries what the master
needs (saying so), or refuses the drive naming what is missing."""

import pytest

from acme_drive import DRIVE, MASTER, NODE, FixedMappingDrive, write_eds
from bus_helpers import channel
from drivers.base import DriveFault
from drivers.protocol import profile as p
from motor_twin.cli import main


def _fixed(pair_factory, tmp_path, *, enable=True, **variant):
    eds = write_eds(tmp_path / "acme.eds", **variant)          # mapping objects rw in the EDS
    return pair_factory(*MASTER, f"drive.eds={eds}", drive=DRIVE, drive_eds=eds, enable=enable,
                        node_class=FixedMappingDrive)


def test_a_refused_mapping_that_carries_what_the_master_needs_is_kept(pair_factory, tmp_path):
    pair = _fixed(pair_factory, tmp_path)
    pdo = pair.master.stats()["pdo"]
    assert pdo["mode"] == "keep"
    assert "refused the mapping write 0x1600:0 = 0 (SDO abort 0x06010002)" in pdo["note"]
    assert "kept, as with drive.pdo: keep" in pdo["note"] and "\n" not in pdo["note"]
    assert pdo["tpdo"] == {"TPDO1": ["0x6041", "0x6064"], "TPDO2": ["0x606C", "0x6077"]}
    assert pdo["rpdo"] == {"RPDO1": ["0x6040", "0x6071"]}
    for k in range(50):                 # RPDO1, disabled by the first step of the procedure, runs again
        x, f = pair.cycle(k, 25.0)
    assert pair.twin.applied_force_N == pytest.approx(25.0)
    assert f == pytest.approx(25.0) and x > 0


def test_a_refused_mapping_without_force_actual_is_refused_naming_it(pair_factory, tmp_path):
    pair = _fixed(pair_factory, tmp_path, enable=False, force_actual=False)
    with pytest.raises(DriveFault) as err:
        pair.master.configure()
    text = str(err.value)
    assert text.startswith(f"node {NODE}: no enabled TPDO carries 0x6077 force actual") and "\n" not in text
    assert "refused the mapping write 0x1600:0 = 0" in text and "its mapping is fixed" in text
    assert pair.twin.state == p.SWITCH_ON_DISABLED                # nothing was enabled


def test_a_run_against_a_fixed_mapping_completes_and_says_it_kept_it(tmp_path, capsys):
    from contextlib import ExitStack

    from motor_twin.config import load_session
    from motor_twin.runtime.bus import open_bus
    from motor_twin.runtime.drives import attach_twin
    from motor_twin.runtime.timing import BusTiming

    eds = write_eds(tmp_path / "acme.eds")
    ch = channel()
    drive_side = load_session(None, [f"bus.channel={ch}", *DRIVE])
    timing = BusTiming(drive_side.bus.bitrate, drive_side.bus.worst_case_stuffing)
    with ExitStack() as stack:
        bus = open_bus(drive_side.bus, True, timing)
        stack.callback(bus.shutdown)
        attach_twin(FixedMappingDrive(bus, drive_side, eds_path=eds), bus, stack)
        args = ["run", "--drive", "cia402", "--set", f"bus.channel={ch}", "--set", "duration_s=0.2",
                "--set", f"drive.eds={eds}", "--report", str(tmp_path / "r.json")]
        for m in MASTER:
            args += ["--set", m]
        rc = main(args)
    out, err = capsys.readouterr()
    assert rc == 0, err
    notes = [line for line in err.splitlines() if "mapping" in line]
    assert notes == [f"motor-twin: note: node {NODE}: the drive refused the mapping write 0x1600:0 = 0 (SDO abort "
                     f"0x06010002), so its mapping is fixed; its own mapping carries what the master needs: kept, "
                     f"as with drive.pdo: keep"]
    assert "e_rms um" in out and "report written to" in out
