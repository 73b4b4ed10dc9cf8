"""Sessions from a YAML file (or the defaults) with ``key=value`` overrides, validated.

Only ``yaml.safe_load`` is used, through safe_text's stricter loader; a file that cannot be read
is one line naming it (yaml_file.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from motor_twin.config.axes import check_axes, merged_axes_data
from motor_twin.config.checks import check_consistency
from motor_twin.config.convert import build, field_value
from motor_twin.config.errors import ConfigError
from motor_twin.config.safe_text import InputError, clip, load_yaml, quoted
from motor_twin.config.schema import Disturbance, Session, Telemetry
from motor_twin.config.yaml_file import read_yaml_file


def load_session(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Session:
    """Read a session YAML (or the defaults), apply ``key=value`` overrides, validate."""
    return session_from_data(*session_data(path, overrides))


def session_data(path: str | Path | None = None,
                 overrides: list[str] | tuple[str, ...] = ()) -> tuple[dict, Path]:
    """The plain data of a session YAML with the overrides applied, not yet validated, and
    the folder its relative paths are taken from."""
    data: dict = {}
    base = Path(".")
    if path is not None:
        path = Path(path)
        base = path.parent
        data = read_yaml_file(path, ConfigError) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: the top level must be a mapping of keys, got {type(data).__name__}")
    for item in overrides:
        _apply_override(data, item)
    return data, base


def session_from_data(data: dict, base: Path = Path(".")) -> Session:
    """The validated session of plain YAML data (what ``load_session`` reads, overrides
    applied); ``base`` is the folder relative paths in it are taken from."""
    session = build(Session, merged_axes_data(data), "")
    session = dataclasses.replace(session, trajectory=_with_base(session.trajectory, base))
    if session.trajectory.path is not None:
        session = dataclasses.replace(session, trajectory=dataclasses.replace(
            session.trajectory, path=_with_base(session.trajectory.path, base)))
    if session.axes:
        session = dataclasses.replace(
            session, axes=tuple(dataclasses.replace(a, trajectory=_with_base(a.trajectory, base))
                                for a in session.axes),
            path=_with_base(session.path, base))
    check_consistency(session)
    check_axes(session)
    return session


# sections whose building does more than convert each key (relative files, merged axes, the
# rerun modes' spelling): a key under them goes through session_from_data
_REBUILT_SECTIONS = ("axes", "path", "trajectory", "telemetry")


def session_with_values(session: Session, values: dict) -> Session | None:
    """``session`` with the dotted keys of ``values`` set and the whole session checked again:
    the session ``session_from_data`` builds from its data with those keys set, without
    building the rest again. Only for keys naming a plain field (a number, a string, a flag)
    through sections alone, of a one-axis session; None for any other key, or a session with
    ``axes`` (whose shared keys the build merges into every axis): then build it from the data."""
    if session.axes:
        return None
    for key, value in values.items():
        parts = key.split(".")
        if parts[0] in _REBUILT_SECTIONS or isinstance(value, (dict, list, tuple)):
            return None
        chain = [session]
        for part in parts[:-1]:
            owner = chain[-1]
            if part not in {f.name for f in dataclasses.fields(owner)}:
                return None
            child = getattr(owner, part)
            if not dataclasses.is_dataclass(child):
                return None
            chain.append(child)
        if type(chain[-1]) in (Telemetry, Disturbance):
            return None
        try:
            new = field_value(type(chain[-1]), parts[-1], value, key)
        except KeyError:
            return None
        for owner, part in reversed(list(zip(chain, parts))):
            new = dataclasses.replace(owner, **{part: new})
        session = new
    check_consistency(session)
    check_axes(session)
    return session


def _with_base(section, base: Path):
    """A trajectory (or XY path) section whose CSV file is taken from ``base`` when relative."""
    if section is None or not section.file or section.kind != "csv":
        return section
    csv_path = Path(section.file)
    if csv_path.is_absolute():
        return section
    return dataclasses.replace(section, file=str(base / csv_path))


def _apply_override(data: dict, item: str) -> None:
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {quoted(item)}: expected key=value, e.g. --set motor.mass=3.0")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except InputError as exc:
        raise ConfigError(f"--set {clip(key)}: {exc}") from None
    except yaml.YAMLError:
        raise ConfigError(f"--set {clip(key)}: value {quoted(raw)} is not valid YAML") from None
    set_value(data, key, value)


def set_value(data: dict, key: str, value: Any) -> None:
    """``data[a][b][c] = value`` for the dotted ``key`` a.b.c, as ``--set`` does (creating
    the mappings on the way)."""
    node = data
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"--set {clip(key)}: {clip('.'.join(parts[:i + 1]))} is not a mapping")
        node = child
    node[parts[-1]] = value
