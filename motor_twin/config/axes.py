"""Several axes in one session: the ``axes:`` entries merged over the top-level sections, the
rules between them (names, node ids, the path's and the gantry's axes), and each axis as an
ordinary one-axis :class:`Session` (``axis_sessions``).

A session without ``axes`` is the one-axis case of the list: ``axis_sessions`` gives it back
as it is, so it loads and runs exactly as before.
"""

from __future__ import annotations

import dataclasses
import math
import re
import zlib
from typing import Any

from motor_twin.config.errors import ConfigError
from motor_twin.config.safe_text import clip, quoted
from motor_twin.config.schema import AXIS_SECTIONS, Session

_AXIS_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,15}")
PATH_START_TOLERANCE_M = 1e-9


def merged_axes_data(data: dict) -> dict:
    """``data`` with each ``axes`` entry's sections merged key by key over the top-level ones
    (before any value is built, so every error still names the key the user wrote)."""
    if "axes" not in data:
        for key in ("path", "gantry", "axes_stop"):
            if data.get(key) is not None:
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
    for i, entry in enumerate(entries):
        name = entry.get("name")
        if isinstance(name, str) and name in owners and entry.get("trajectory"):
            raise ConfigError(f"axes[{i}].trajectory: axis {name} {owners[name]}; drop its own trajectory")


def check_axes(s: Session) -> None:
    """The rules between the axes of ``s``, and each axis's own one-axis rules."""
    if not s.axes:
        return
    from motor_twin.config.checks import check_consistency

    names: dict[str, int] = {}
    nodes: dict[int, str] = {}
    for i, a in enumerate(s.axes):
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
        _check_path(s)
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


def _check_path(s: Session) -> None:
    p = s.path
    for key in ("center_m", "end_m"):
        value = getattr(p, key)
        if len(value) != 2:
            raise ConfigError(f"path.{key}: expected [x, y] in m, got {quoted(list(value))}")
    if p.kind == "circle":
        a = math.radians(p.start_angle_deg)
        x0 = p.center_m[0] + p.radius_m * math.cos(a)
        y0 = p.center_m[1] + p.radius_m * math.sin(a)
        if math.hypot(x0, y0) > PATH_START_TOLERANCE_M + 1e-12 * p.radius_m:
            cx, cy = -p.radius_m * math.cos(a), -p.radius_m * math.sin(a)
            raise ConfigError(f"path.center_m: the circle starts at ({_m(x0)}, {_m(y0)}) m, but the axes start "
                              f"at rest at (0, 0); with radius_m {p.radius_m:g} and start_angle_deg "
                              f"{p.start_angle_deg:g} the centre is [{_m(cx)}, {_m(cy)}]")
    if p.kind == "line" and math.hypot(*p.end_m) == 0.0:
        raise ConfigError("path.end_m: the line goes from (0, 0) to end_m; give a point other than (0, 0)")
    if p.kind == "csv" and not p.file:
        raise ConfigError("path.file: required when path.kind is csv (columns t_s,x_m,y_m)")


def _m(value: float) -> str:
    """A coordinate in m for a message: round-off below a nanometre shown as 0."""
    return f"{round(value, 9) + 0.0:.6g}"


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
    traj = out.get("trajectory")
    if isinstance(traj, dict) and traj.get("path") is None and traj.get("path_coordinate", 0) == 0:
        out["trajectory"] = {k: v for k, v in traj.items() if k not in ("path", "path_coordinate")}
    return out
