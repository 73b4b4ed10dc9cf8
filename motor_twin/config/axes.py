"""Several axes in one session: the ``axes:`` entries merged over the top-level sections, the
rules between them (names, node ids, the path's and the gantry's axes), and each axis as an
ordinary one-axis :class:`Session` (``axis_sessions``).

A session without ``axes`` is the one-axis case of the list: ``axis_sessions`` gives it back
as it is, so it loads and runs exactly as before.
"""

from __future__ import annotations

import dataclasses
import re
import zlib
from typing import Any

from motor_twin.config.checks import check_consistency, check_path
from motor_twin.config.errors import ConfigError
from motor_twin.config.safe_text import clip, quoted
from motor_twin.config.schema import AXIS_SECTIONS, Session

_AXIS_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,15}")


def merged_axes_data(data: dict) -> dict:
    """``data`` with each ``axes`` entry's sections merged key by key over the top-level ones
    (before any value is built, so every error still names the key the user wrote)."""
    if "axes" not in data:
        for key in ("path", "gantry", "axes_stop"):
            if data.get(key) not in (None, "all"):
                raise ConfigError(f"{key}: needs axes: a list of the session's axes, e.g. "
                                  f"axes: [{{name: x, drive: {{node_id: 1}}}}, {{name: y, drive: {{node_id: 2}}}}]")
        return data
    entries = data["axes"]
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"axes: expected a list of at least one axis (each with a name and its own "
                          f"drive.node_id), got {quoted(entries)}")
    merged = []
    for i, entry in enumerate(entries):
        where = f"axes[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping with name and any of {', '.join(AXIS_SECTIONS)}, "
                              f"got {quoted(entry)}")
        unknown = sorted((k for k in entry if k != "name" and k not in AXIS_SECTIONS), key=str)
        if unknown:
            raise ConfigError(f"{where}.{clip(str(unknown[0]))}: unknown key; allowed here: name, "
                              f"{', '.join(AXIS_SECTIONS)}")
        out = {"name": entry.get("name")}
        for section in AXIS_SECTIONS:
            top, own = data.get(section), entry.get(section)
            if own is not None and not isinstance(own, dict):
                raise ConfigError(f"{where}.{section}: expected a mapping of keys, got {quoted(own)}")
            out[section] = _merge(top if isinstance(top, dict) else {}, own or {})
        merged.append(out)
    _check_trajectory_owner(data, entries)
    return {**data, "axes": merged}


def _merge(base: dict, over: dict) -> dict:
    """``over`` on ``base`` key by key, into nested mappings; a list or a value replaces."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _check_trajectory_owner(data: dict, entries: list) -> None:
    """An axis on the XY path follows the path, the second gantry axis the first one's
    trajectory: a trajectory of their own would be silently unused."""
    owners = {}
    path, gantry = data.get("path"), data.get("gantry")
    if isinstance(path, dict):
        for name in path.get("axes") or ("x", "y"):
            owners[name] = "follows path (an XY path)"
    if isinstance(gantry, dict):
        names = gantry.get("axes") or ("y1", "y2")
        if isinstance(names, list) and len(names) == 2:
            owners[names[1]] = f"follows {names[0]}'s trajectory (gantry)"
    top = data.get("trajectory") if isinstance(data.get("trajectory"), dict) else {}
    for i, entry in enumerate(entries):
        name, own = entry.get("name"), entry.get("trajectory")
        # a stored session repeats the shared trajectory in each entry: only a change is refused
        if isinstance(name, str) and name in owners and own and _merge(top, own) != top:
            raise ConfigError(f"axes[{i}].trajectory: axis {name} {owners[name]}; drop its own trajectory")


def check_axes(s: Session) -> None:
    """The rules between the axes of ``s``, and each axis's own one-axis rules."""
    if not s.axes:
        return
    names: dict[str, int] = {}
    nodes: dict[int, str] = {}
    for i, a in enumerate(s.axes):
        if not a.name:
            raise ConfigError(f"axes[{i}].name: required: a short identifier, e.g. x, y, y1")
        if not _AXIS_NAME.fullmatch(a.name):
            raise ConfigError(f"axes[{i}].name: {quoted(a.name)}: a short identifier (a letter, then letters, "
                              f"digits or _; at most 16), e.g. x, y, y1")
        if a.name in names:
            raise ConfigError(f"axes[{i}].name: {a.name} is also axes[{names[a.name]}]'s name; each axis its own")
        names[a.name] = i
        node = a.drive.node_id
        if node in nodes:
            raise ConfigError(f"axes[{i}].drive.node_id: {node} is also axis {nodes[node]}'s; each axis its own "
                              f"node id (1-127)")
        if node == s.master.node_id:
            raise ConfigError(f"axes[{i}].drive.node_id: {node} is the master's (master.node_id); choose another")
        nodes[node] = a.name
    used: dict[str, str] = {}
    if s.path is not None:
        _check_pair("path.axes", s.path.axes, names, used, "path")
        check_path(s.path, "path")
    if s.gantry is not None:
        _check_pair("gantry.axes", s.gantry.axes, names, used, "gantry")
    for i, one in enumerate(axis_sessions(s)):
        try:
            check_consistency(one)
        except ConfigError as exc:
            raise ConfigError(f"axes[{i}] ({s.axes[i].name}): {exc}") from None


def _check_pair(key: str, pair: tuple[str, ...], names: dict, used: dict, owner: str) -> None:
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ConfigError(f"{key}: name two different axes, e.g. [{', '.join(list(names)[:2])}]; "
                          f"got {quoted(list(pair))}")
    for name in pair:
        if name not in names:
            raise ConfigError(f"{key}: {quoted(name)} is not an axis of the session; its axes: {', '.join(names)}")
        if name in used:
            raise ConfigError(f"{key}: axis {name} is in {used[name]} already; an axis follows one of them")
        used[name] = owner


def axis_seed(seed: int, name: str) -> int:
    """The seed of one axis, from the session's seed and the axis's name (so reordering the
    list keeps each axis's random disturbances)."""
    return zlib.crc32(f"{seed}/{name}".encode()) & 0xFFFFFFFF


def axis_sessions(session: Session) -> list[Session]:
    """Each axis of ``session`` as a complete one-axis Session: its own sections, its node id,
    a seed of its own, and its trajectory (one coordinate of the XY path, or the first gantry
    axis's). A session without ``axes`` is its own only axis."""
    if not session.axes:
        return [session]
    path, gantry = session.path, session.gantry
    by_name = {a.name: a for a in session.axes}
    out = []
    for a in session.axes:
        trajectory = a.trajectory
        if path is not None and a.name in path.axes:
            trajectory = dataclasses.replace(trajectory, kind="path", path=path,
                                             path_coordinate=path.axes.index(a.name))
        elif gantry is not None and a.name == gantry.axes[1] and gantry.axes[0] in by_name:
            trajectory = by_name[gantry.axes[0]].trajectory
        out.append(dataclasses.replace(
            session, seed=axis_seed(session.seed, a.name), motor=a.motor, encoder=a.encoder, drive=a.drive,
            controller=a.controller, trajectory=trajectory, axes=(), path=None, gantry=None, axes_stop="all"))
    return out


def axis_names(session: Session) -> list[str]:
    """The axes' names in their order; a one-axis session's only axis is named by its
    ``health.axis`` or else ``axis``."""
    return [a.name for a in session.axes] if session.axes else [session.health.axis or "axis"]


def plain_without_axes(data: dict[str, Any]) -> dict[str, Any]:
    """A session's plain data without the multi-axis keys it leaves at their defaults, so a
    one-axis session's data (its recording, ``twin-config``) reads as it always has."""
    out = dict(data)
    for key, unset in (("axes", []), ("path", None), ("gantry", None), ("axes_stop", "all")):
        if key in out and out[key] == unset:
            del out[key]
    out["trajectory"] = _without_path(out.get("trajectory"))
    if isinstance(out.get("axes"), list):
        out["axes"] = [{**a, "trajectory": _without_path(a.get("trajectory"))} if isinstance(a, dict) else a
                       for a in out["axes"]]
    return out


def _without_path(traj):
    if isinstance(traj, dict) and traj.get("path") is None and traj.get("path_coordinate", 0) == 0:
        return {k: v for k, v in traj.items() if k not in ("path", "path_coordinate")}
    return traj
