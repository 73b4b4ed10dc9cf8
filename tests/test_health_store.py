"""The health store under concurrent writers and a killed writer, and the record a run
appends with --health (axis key, confidence, excitation, how the session ended)."""

import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from motor_twin.cli import main
from motor_twin.health.store import HealthStore

WRITER = textwrap.dedent("""
    import sys, time
    from motor_twin.health.record import Estimate, Record
    from motor_twin.health.store import HealthStore
    path, count, tag = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    store = HealthStore.create_or_open(path)
    print("ready", flush=True)
    i = 0
    while count < 0 or i < count:
        rec = Record(axis="x", controller="diarc", wall_s=time.time(), rate_hz=2000.0, trajectory="sine",
                     duration_s=1.0, ended="completed", e_rms_m=1e-6, e_final_m=1e-6, speed_rms_m_s=0.5,
                     speed_peak_m_s=1.0, axis_name=tag,
                     estimates=[Estimate(n, 1.0 + i, 0.01, True, 0.5) for n in ("mass", "viscous", "coulomb", "offset")])
        store.append_session([rec, Record(**{**rec.__dict__, "controller": "iarc"})])
        i += 1
        print(i, flush=True)
""")


def _writer(tmp_path, store, count, tag):
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    return subprocess.Popen([sys.executable, str(script), str(store), str(count), tag],
                            stdout=subprocess.PIPE, text=True)


def test_two_processes_appending_at_once_lose_nothing(tmp_path):
    store = tmp_path / "h.db"
    procs = [_writer(tmp_path, store, 200, tag) for tag in ("a", "b")]
    for p in procs:
        out, _ = p.communicate(timeout=300)
        assert p.returncode == 0, out[-500:]
    with HealthStore.open_existing(store) as s:
        recs = s.records(axis="x", controller="diarc")
        assert len(recs) == 400
        assert sorted(r.session for r in recs) == list(range(1, 401))       # no number taken twice
        assert {r.axis_name for r in recs} == {"a", "b"}
        assert len(s.records(controller="iarc")) == 400
        assert all(len(r.estimates) == 4 for r in recs)


def test_a_writer_killed_mid_run_leaves_every_finished_session(tmp_path):
    store = tmp_path / "h.db"
    p = _writer(tmp_path, store, -1, "k")
    assert p.stdout.readline().strip() == "ready"
    done = 0
    while done < 30:
        done = int(p.stdout.readline())
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    with HealthStore.open_existing(store) as s:
        diarc, iarc = s.records(controller="diarc"), s.records(controller="iarc")
        assert len(diarc) >= done and len(diarc) == len(iarc)       # a session is whole or absent
        assert all(len(r.estimates) == 4 for r in diarc + iarc)
    assert sqlite3.connect(store).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def _records(path):
    with HealthStore.open_existing(path) as s:
        return s.records()


def test_run_appends_one_record_per_controller_with_confidence(tmp_path, capsys):
    store = tmp_path / "h.db"
    rc = main(["compare", "--in-process", "--controllers", "diarc,darc", "--health", str(store),
               "--set", "duration_s=4", "--set", "health.axis=x-axis", "--set", "health.temperature_C=31.5"])
    assert rc == 0
    assert "health record appended" in capsys.readouterr().out
    recs = _records(store)
    assert [(r.axis, r.controller, r.session) for r in recs] == [("x-axis", "darc", 1), ("x-axis", "diarc", 1)]
    diarc = recs[1]
    assert diarc.ended == "completed" and diarc.temperature_C == 31.5 and diarc.speed_peak_m_s == pytest.approx(1.0)
    assert [e.name for e in diarc.estimates] == ["mass", "viscous", "coulomb", "offset"]
    for e in diarc.estimates:
        assert e.identified and 0 < e.se < 0.2 * abs(e.value)
        assert abs(e.value - e.true) < 6 * e.se + 0.01 * abs(e.true)
    assert all(math.isnan(e.se) for e in recs[0].estimates)        # DARC: no covariance


def test_a_one_way_move_leaves_coulomb_and_offset_not_identified(tmp_path):
    csv = tmp_path / "oneway.csv"
    rows = [f"{0.01 * i:.2f},{0.2 * (1 - math.cos(math.pi * min(0.01 * i, 3.0) / 3.0)):.6f}" for i in range(351)]
    csv.write_text("t_s,position_m\n" + "\n".join(rows) + "\n")
    store = tmp_path / "h.db"
    assert main(["run", "--in-process", "--health", str(store), "--set", "health.axis=y",
                 "--set", "trajectory.kind=csv", "--set", f"trajectory.file={csv}"]) == 0
    flags = {e.name: e.identified for e in _records(store)[0].estimates}
    assert flags == {"mass": True, "viscous": False, "coulomb": False, "offset": False}


def test_an_interrupted_run_is_recorded_as_interrupted(tmp_path, monkeypatch):
    from motor_twin.runtime import session as rs

    real = rs.build_controller

    def interrupted_at_1_5_s(*args, **kw):      # Ctrl-C in the middle of the run
        ctrl = real(*args, **kw)
        step = ctrl.step

        def step_until(t, *a):
            if t >= 1.5:
                raise KeyboardInterrupt
            return step(t, *a)
        ctrl.step = step_until
        return ctrl

    monkeypatch.setattr(rs, "build_controller", interrupted_at_1_5_s)
    store = tmp_path / "h.db"
    assert main(["run", "--in-process", "--health", str(store), "--set", "health.axis=z"]) == 130
    (rec,) = _records(store)
    assert rec.ended == "interrupted" and rec.duration_s == pytest.approx(1.5)


def test_bus_run_keys_the_record_by_the_drive_identity(tmp_path):
    store = tmp_path / "h.db"
    assert main(["run", "--set", f"health.store={store}", "--set", "duration_s=1"]) == 0     # the session's key
    (rec,) = _records(store)
    assert rec.axis == "cia402:00000000-00004D54-00000001" and rec.revision == "0x00010000"


@pytest.mark.parametrize("content, says", [
    (None, "no such file"), (b"", "the file is empty"), (b"not sqlite at all" * 20, "not a readable SQLite store"),
    ("foreign", "another program"),
])
def test_a_store_that_is_not_ours_is_one_line_exit_2(tmp_path, capsys, content, says):
    path = tmp_path / "h.db"
    if content == "foreign":
        sqlite3.connect(path).execute("CREATE TABLE t (x)")
    elif content is not None:
        path.write_bytes(content)
    if content in (None, b""):           # a writer starts a new store there; a reader refuses
        with pytest.raises(Exception, match=says):
            HealthStore.open_existing(path)
        return
    rc = main(["run", "--in-process", "--health", str(path), "--set", "health.axis=a", "--set", "duration_s=0.1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and says in err and len(err.splitlines()) == 1


def test_in_process_run_without_an_axis_name_is_refused_before_it_runs(tmp_path, capsys):
    rc = main(["run", "--in-process", "--health", str(tmp_path / "h.db")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "health.axis" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "h.db").exists()


def test_a_run_a_drive_fault_ended_is_recorded_as_a_fault_and_never_a_trend_point(tmp_path):
    from motor_twin.health.assess import assess_history

    store = tmp_path / "h.db"
    rc = main(["run", "--health", str(store), "--set", "drive.following_error_limit=0.000003", "--set", "duration_s=1"])
    assert rc == 1
    (rec,) = _records(store)
    assert rec.ended.startswith("fault: ") and "following error" in rec.ended
    assert all(p.points == 0 for p in assess_history([rec]).parameters)


def test_a_second_drive_node_keys_its_record_by_its_own_identity(tmp_path):
    from pathlib import Path

    import drivers.twin

    eds = (Path(drivers.twin.__file__).parent / "motor_twin.eds").read_text()
    head, sub4 = eds.split("[1018sub4]", 1)
    eds2 = tmp_path / "second.eds"
    eds2.write_text(head + "[1018sub4]" + sub4.replace("DefaultValue=0x00000001", "DefaultValue=0x0000002A", 1))
    store = tmp_path / "h.db"
    for extra in ([], ["--set", "drive.node_id=2", "--set", f"drive.eds={eds2}"]):
        assert main(["run", "--health", str(store), "--set", "duration_s=0.5", *extra]) == 0
    axes = [r.axis for r in _records(store)]
    assert sorted(axes) == ["cia402:00000000-00004D54-00000001", "cia402:00000000-00004D54-0000002A"]


def _eds_with_a_temperature(tmp_path, raw: int):
    """The twin's EDS with a manufacturer-specific temperature 0x2200:0 (INTEGER16, tenths of
    a degree C) holding ``raw``: the twin answers its SDO upload as a drive would."""
    from pathlib import Path

    import drivers.twin

    eds = (Path(drivers.twin.__file__).parent / "motor_twin.eds").read_text()
    eds = eds.replace("[ManufacturerObjects]\nSupportedObjects=3\n", "[ManufacturerObjects]\nSupportedObjects=4\n4=0x2200\n", 1)
    eds += ("\n[2200]\nParameterName=Motor temperature\nObjectType=0x7\nDataType=0x0003\nAccessType=ro\n"
            f"DefaultValue={raw}\nPDOMapping=0\n")
    path = tmp_path / "warm.eds"
    path.write_text(eds)
    return path


def test_a_run_over_the_bus_records_the_temperature_the_drive_object_holds(tmp_path, capsys):
    store = tmp_path / "h.db"
    eds = _eds_with_a_temperature(tmp_path, 412)
    common = ["run", "--health", str(store), "--set", "duration_s=0.5", "--set", f"drive.eds={eds}"]
    assert main([*common, "--set", "health.temperature_object='0x2200:0'", "--set", "health.temperature_scale=0.1"]) == 0
    assert "41.2 C from 0x2200:0" in capsys.readouterr().out
    # given by hand, health.temperature_C wins; an object the drive lacks: the record without one, said so
    assert main([*common, "--set", "health.temperature_object=0x2200:0", "--set", "health.temperature_C=25"]) == 0
    assert main([*common, "--set", "health.temperature_object=0x2300:0"]) == 0
    out = capsys.readouterr().out
    assert "0x2300:0: the drive has no such object: no temperature recorded" in out
    temps = [r.temperature_C for r in _records(store)]
    assert temps[0] == pytest.approx(41.2) and temps[1:] == [25.0, None]


@pytest.mark.parametrize("value, says", [("0x2200", "in quotes"), ("'2200:0'", "0xINDEX:SUB"),
                                         ("'0x2200:256'", "subindex 0-255")])
def test_a_temperature_object_not_an_address_is_one_line_exit_2(tmp_path, capsys, value, says):
    rc = main(["run", "--health", str(tmp_path / "h.db"), "--set", f"health.temperature_object={value}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "health.temperature_object" in err and says in err and len(err.splitlines()) == 1
    assert not (tmp_path / "h.db").exists()


def test_an_in_process_run_cannot_read_a_temperature_object(tmp_path, capsys):
    rc = main(["run", "--in-process", "--health", str(tmp_path / "h.db"), "--set", "health.axis=a",
               "--set", "health.temperature_object=0x2200:0"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "no drive to read it from" in err and len(err.splitlines()) == 1


def test_a_temperature_object_the_master_s_eds_lacks_is_uploaded_and_read_as_an_integer(tmp_path, pair_factory):
    # the drive has 0x2200 (its own EDS); the master's dictionary (the twin's EDS) does not
    pair = pair_factory("health.temperature_object=0x2200:0", drive_eds=str(_eds_with_a_temperature(tmp_path, -7)))
    for k in range(20):
        pair.cycle(k, 0.0)
    pair.master.disable()
    assert pair.master.stats()["objects_at_end"] == {"0x2200:0": -7}
