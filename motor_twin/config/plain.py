"""A session as plain data and back: the mapping a recording stores and ``twin-config``
writes (each disturbance with only its kind's keys), and the (dotted key, value) rows of
``motor-twin check``."""

from __future__ import annotations

import dataclasses
from typing import Any

from motor_twin.config.axes import plain_without_axes
from motor_twin.config.errors import ConfigError
from motor_twin.config.loader import session_from_data
from motor_twin.config.safe_text import quoted
from motor_twin.config.schema import DISTURBANCE_KEYS, Session


def session_to_data(session: Session) -> dict:
    """The plain data of ``session`` as a session file holds it: mappings and lists, each
    disturbance with only the keys its kind reads (what ``build`` accepts from a user).
    ``session_from_data`` reads it back into an equal Session; a recording stores it and
    ``twin-config`` writes it."""
    data = plain_without_axes(_plain(dataclasses.asdict(session)))
    data["motor"]["disturbances"] = [_disturbance_keys(d) for d in data["motor"]["disturbances"]]
    for axis in data.get("axes") or ():
        axis["motor"]["disturbances"] = [_disturbance_keys(d) for d in axis["motor"]["disturbances"]]
    return data


def session_from_record(data: dict) -> Session:
    """The Session a recording stored (``session_to_data``). Recordings written before the
    disturbances were stored by their kind hold every field of each one; the fields a kind
    does not read are dropped here (they held their defaults: the loader refuses any other
    value), so those recordings read back too. Every other check is the user's file's."""
    if not isinstance(data, dict):
        raise ConfigError(f"the recorded session: expected a mapping of keys, got {quoted(data)}")
    data = plain_without_axes(data)       # every field stored: the multi-axis ones at their defaults
    data = _kind_keys_of_motor(data)
    if isinstance(data.get("axes"), list):
        data = {**data, "axes": [_kind_keys_of_motor(a) if isinstance(a, dict) else a for a in data["axes"]]}
    return session_from_data(data)


def _kind_keys_of_motor(data: dict) -> dict:
    motor = data.get("motor")
    if isinstance(motor, dict) and isinstance(motor.get("disturbances"), list):
        data = {**data, "motor": {**motor, "disturbances": [
            _disturbance_keys(d) if isinstance(d, dict) else d for d in motor["disturbances"]]}}
    return data


def _disturbance_keys(d: dict) -> dict:
    uses = DISTURBANCE_KEYS.get(d.get("kind", "constant"))
    if uses is None:                     # an unknown kind: left for build to name
        return d
    return {k: v for k, v in d.items() if k == "kind" or k in uses}


def _plain(value: Any) -> Any:
    """Tuples as lists, recursively: data any YAML or JSON writer takes as it is."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


UNSET_MULTI_AXIS = {"axes": (), "path": None, "gantry": None, "axes_stop": "all", "path_coordinate": 0}


def describe(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Flatten a config into (dotted key, value) rows for ``motor-twin check``."""
    rows: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if f.name in UNSET_MULTI_AXIS and value == UNSET_MULTI_AXIS[f.name]:
            continue                   # a one-axis session's rows read as they always have
        if dataclasses.is_dataclass(value):
            rows.extend(describe(value, key + "."))
        elif isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
            for i, item in enumerate(value):
                rows.extend(describe(item, f"{key}[{i}]."))
        else:
            rows.append((key + (f" [{f.metadata['unit']}]" if f.metadata.get("unit") else ""), value))
    return rows
