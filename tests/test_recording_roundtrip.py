"""Every recording reads back into the session it ran: each shipped config and a compare of
the disturbed one through inspect, report and twin-config, sessions drawn from the schema
through the stored data (and through the data recordings held before it was stored by
kind), and a CSV trajectory."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from motor_twin.config import convert, plain, schema as cfg
from motor_twin.cli import main
from motor_twin.config import ConfigError, Session, load_session, session_from_data, session_to_data

# the one-axis configs: a session with several axes writes no recording yet (docs/axes.md)
CONFIGS = sorted(p for p in (Path(__file__).parent.parent / "configs").glob("*.yaml")
                 if "axes" not in (yaml.safe_load(p.read_text()) or {}))
SHORT = ["duration_s=0.3"]


def _stored(session: Session) -> dict:
    """What a recording holds: the session's data through JSON."""
    return json.loads(json.dumps(session_to_data(session)))


def _stored_before(session: Session) -> dict:
    """What recordings held before the disturbances were stored by kind: every field."""
    return json.loads(json.dumps(plain._plain(dataclasses.asdict(session))))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_a_recording_of_each_shipped_config_reads_back_inspects_reports_and_makes_a_twin(path, tmp_path, capsys):
    from motor_twin.telemetry.recording import read_recording

    rrd, axis = tmp_path / "run.rrd", tmp_path / "axis.yaml"
    sets = [a for o in SHORT for a in ("--set", o)]
    assert main(["run", str(path), "--in-process", *sets, "--rerun", f"save={rrd}"]) == 0
    capsys.readouterr()
    (run,) = read_recording(rrd)
    assert run.session() == load_session(path, SHORT)
    assert main(["inspect", str(rrd)]) == 0
    assert main(["report", str(rrd), "-o", str(tmp_path / "report.html")]) == 0
    assert main(["twin-config", str(rrd), "-o", str(axis)]) == 0
    twin = load_session(axis)                 # the twin's file reads as a user's file
    assert twin.motor.disturbances == run.session().motor.disturbances


def test_compare_of_the_disturbed_session_inspects_reports_and_makes_a_twin(tmp_path, capsys):
    """Every kind of disturbance, a payload change and ripple, recorded by compare."""
    disturbed = Path(__file__).parent.parent / "configs" / "disturbed.yaml"
    kinds = ("motor.disturbances=[{kind: step, at_s: 0.4, value: 15.0}, {kind: sine, amplitude: 2.0, "
             "frequency_hz: 3.0}, {kind: random, amplitude: 0.5, bandwidth_hz: 20.0}, {kind: constant, value: 1.0}]")
    sets = ["--set", "duration_s=0.8", "--set", kinds, "--set", "motor.payload_change={at_s: 0.5, mass: 3.0}"]
    rrd = tmp_path / "cmp.rrd"
    assert main(["compare", str(disturbed), "--in-process", *sets, "--rerun", f"save={rrd}"]) == 0
    compared = capsys.readouterr().out
    assert main(["inspect", str(rrd)]) == 0
    inspected = capsys.readouterr().out

    def table(text):
        lines = text.splitlines()
        start = next(i for i, line in enumerate(lines) if line.startswith("run "))
        return lines[start:start + 6]
    assert table(inspected) == table(compared)
    assert main(["report", str(rrd), "-o", str(tmp_path / "report.html")]) == 0
    assert main(["twin-config", str(rrd), "-o", str(tmp_path / "axis.yaml")]) == 0
    twin = load_session(tmp_path / "axis.yaml")
    assert [d.kind for d in twin.motor.disturbances] == ["step", "sine", "random", "constant"]


def test_a_csv_trajectory_reads_back_from_its_recorded_path(tmp_path, capsys):
    from motor_twin.telemetry.recording import read_recording

    csv = tmp_path / "path.csv"
    csv.write_text("t_s,position_m\n" + "".join(f"{i * 0.01:.2f},{0.01 * math.sin(i * 0.05):.6f}\n"
                                                 for i in range(61)))
    session = tmp_path / "s.yaml"
    session.write_text("trajectory: {kind: csv, file: path.csv}\n")
    rrd = tmp_path / "run.rrd"
    assert main(["run", str(session), "--in-process", "--rerun", f"save={rrd}"]) == 0
    (run,) = read_recording(rrd)
    assert run.session() == load_session(session)
    assert main(["inspect", str(rrd)]) == 0
    assert "csv" in capsys.readouterr().out


# ------------------------------------------------------------------ sessions drawn from the schema

def _read_back(stored: dict) -> Session:
    """The session a recording's reader makes of stored metadata."""
    import numpy as np

    from motor_twin.telemetry.recording import RecordedRun

    return RecordedRun("drawn.rrd", "diarc", {"config": stored}, {}, np.zeros(0, dtype=np.int64)).session()


def _field_values(cls: type, path: str):
    """A strategy of plain data for config dataclass ``cls``: each key left out (its default)
    or drawn within what the schema allows (range, choices, list shapes)."""
    hints, fields = convert._fields_of(cls)
    parts, sections = {}, {}
    for name, f in fields.items():
        strategy = _value(hints[name], f, f"{path}.{name}")
        if strategy is not None:
            # a section is always there (its keys are drawn); a plain key is left out or drawn
            (sections if dataclasses.is_dataclass(hints[name]) else parts)[name] = strategy
    if cls is cfg.Disturbance:
        return st.sampled_from(sorted(cfg.DISTURBANCE_KEYS)).flatmap(
            lambda kind: st.fixed_dictionaries({"kind": st.just(kind)}, optional={
                k: parts[k] for k in cfg.DISTURBANCE_KEYS[kind] if k in parts}))
    return st.fixed_dictionaries(sections, optional=parts)


def _value(tp, f, path):
    meta = f.metadata
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        inner = next(a for a in typing.get_args(tp) if a is not type(None))
        drawn = _value(inner, f, path)
        return None if drawn is None else st.one_of(st.none(), drawn)
    if dataclasses.is_dataclass(tp):
        return _field_values(tp, path)
    if origin is tuple:
        args = typing.get_args(tp)
        if dataclasses.is_dataclass(args[0]):
            return st.lists(_field_values(args[0], path), min_size=1, max_size=3)
        return None                      # gains, boxes, multisines: their own checks tie them together
    if meta.get("choices"):
        return st.sampled_from(meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if tp is bool:
        return st.booleans()
    if tp is int and lo is not None:
        return st.integers(int(lo) + bool(meta.get("lo_open")), int(hi))
    if tp is float and lo is not None:
        return st.floats(lo, hi, exclude_min=bool(meta.get("lo_open")), allow_nan=False)
    return None                          # free text (bus channel, EDS, files): a default that exists


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(_field_values(Session, ""), st.lists(_field_values(cfg.Disturbance, "motor.disturbances"), max_size=4))
def test_sessions_drawn_from_the_schema_read_back_equal_from_what_a_recording_stores(data, disturbances):
    data["motor"]["disturbances"] = disturbances       # every session kind, and several of each
    try:
        session = session_from_data(data)
    except ConfigError:
        assume(False)                    # a draw the checks between fields refuse: not a session
    assert _read_back(_stored(session)) == session
    assert _read_back(_stored_before(session)) == session      # recordings already written
    # twin-config writes the same data as YAML, which a user's loader reads back
    assert session_from_data(yaml.safe_load(yaml.safe_dump(session_to_data(session)))) == session
