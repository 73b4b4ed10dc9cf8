"""Plain YAML data -> the frozen dataclasses of the schema, key by key: unknown keys, wrong
types and values out of a field's range raise :class:`ConfigError` naming the dotted key and
what is allowed."""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any

from motor_twin.config.errors import ConfigError
from motor_twin.config.safe_text import clip, quoted
from motor_twin.config.schema import DISTURBANCE_KEYS, MAX_STRING, Disturbance, Telemetry


def _yaml_rerun_modes(value: Any) -> Any:
    # YAML 1.1 reads a bare `off` as false: `rerun: [off]` or `rerun: off` means the mode
    # "off", nothing else. A single mode may be written without the list brackets.
    if value is False:
        return ["off"]
    if isinstance(value, str):
        return [value]
    if isinstance(value, list):
        return ["off" if v is False else v for v in value]
    return value


@functools.lru_cache(maxsize=None)
def _fields_of(cls: type):
    """(type hints, fields by name) of a config dataclass (resolving hints costs ~0.1 ms)."""
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls)}


def build(cls: type, data: Any, path: str):
    """Build dataclass ``cls`` from plain YAML data, checking every key against its field."""
    where = path or "the session"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of keys, got {quoted(data)}")
    hints, fields = _fields_of(cls)
    unknown = sorted(set(data) - set(fields), key=str)        # keys may be numbers too
    if unknown:
        name = f"{path}.{unknown[0]}" if path else str(unknown[0])
        raise ConfigError(f"{clip(name)}: unknown key; allowed here: {', '.join(fields)}")
    if cls is Telemetry and "rerun" in data:
        data = {**data, "rerun": _yaml_rerun_modes(data["rerun"])}
    kind = data.get("kind", "constant")
    if cls is Disturbance and isinstance(kind, str) and kind in DISTURBANCE_KEYS:
        uses = DISTURBANCE_KEYS[kind]
        ignored = sorted(k for k in data if k != "kind" and k not in uses)
        if ignored:
            raise ConfigError(f"{path}.{ignored[0]}: a {kind} disturbance does not use it; "
                              f"its keys: {', '.join(uses)}")
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = _convert(hints[name], data[name], f"{path}.{name}" if path else name, f.metadata)
    return cls(**values)


def field_value(cls: type, name: str, value: Any, path: str):
    """Field ``name`` of config dataclass ``cls`` from plain YAML data at the dotted ``path``,
    converted and checked as ``build`` does for that key (KeyError: ``cls`` has no such field)."""
    hints, fields = _fields_of(cls)
    return _convert(hints[name], value, path, fields[name].metadata)


def _convert(tp: Any, value: Any, path: str, meta: Any):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, path, meta)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {quoted(value)}")
        item_meta = {"max_len": (meta or {}).get("max_len", MAX_STRING)}
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]", item_meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected a list of {len(args)} values, got {len(value)}")
        out = tuple(_convert(a, v, f"{path}[{i}]", item_meta) for i, (a, v) in enumerate(zip(args, value)))
        if len(out) == 2 and all(isinstance(v, float) for v in out) and not out[0] < out[1]:
            raise ConfigError(f"{path}: expected [min, max] with min < max, got {quoted(list(value))}")
        return out
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            value = _number_from_string(value, path)
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be a finite number, got {value}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{path}: expected an integer, got {quoted(value)}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {quoted(value)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected {(meta or {}).get('expect') or 'a string'}, got {quoted(value)}")
        limit = (meta or {}).get("max_len") or MAX_STRING
        if len(value) > limit:
            raise ConfigError(f"{path}: a string of {len(value)} characters is too long; "
                              f"at most {limit} allowed")
    _check_range(value, path, meta or {})
    return value


def _number_from_string(value: Any, path: str) -> float:
    # YAML 1.1 reads "1e-6" (no dot) as a string; accept it as the number it plainly is.
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    raise ConfigError(f"{path}: expected a number, got {quoted(value)}")


def _check_range(value: Any, path: str, meta: dict) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{path}: {quoted(value)} is not allowed; choose one of {', '.join(choices)}")
    lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit", "")
    if lo is None or not isinstance(value, (int, float)):
        return
    low_bad = value <= lo if meta.get("lo_open") else value < lo
    if low_bad or (hi is not None and value > hi):
        left = "(" if meta.get("lo_open") else "["
        unit_txt = f" {unit}" if unit else ""
        def num(x):                        # integers as integers: 4294967295, not 4.29497e+09
            return str(x) if isinstance(x, int) else f"{x:g}"
        raise ConfigError(f"{path}: {num(value)} is out of range; allowed {left}{num(lo)}, {num(hi)}]{unit_txt}")
