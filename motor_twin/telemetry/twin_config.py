"""The twin of an axis, from a recording of it (``motor-twin twin-config RUN.rrd -o axis.yaml``).

A run against a real drive ends with the estimator's final physical parameters (section
3.3 of the paper: least squares on the plant model, so the estimates are the axis's
mass, viscous and Coulomb friction and force offset, not tuning numbers). Written as the
``motor.*`` of a session file -- the rest of the run's session kept, the drive set to
the twin on the in-process bus -- they make a twin that behaves like that axis, so
``motor-twin compare axis.yaml`` predicts how each controller would do on it.

The controller's parameter box is centred on the estimates (half to one and a half
times each, the offset +-50 N), so Assumption 1 holds for the new twin with the same room
the default box gives, and the initial estimates stay the run's where they fit in it.
"""

from __future__ import annotations

import math
from datetime import datetime, timezone

import yaml

from motor_twin.config import PARAMETER_NAMES, ConfigError, session_from_data, session_to_data

_SPREAD = {"mass": (0.5, 1.5), "viscous": (0.5, 1.5), "coulomb": (0.5, 1.5)}
_OFFSET_SPAN_N = 50.0


class TwinConfigError(ValueError):
    """A recording a twin cannot be made from; one line."""


def twin_config(run) -> tuple[dict, dict]:
    """(session data for the twin, the final estimates by name) from a RecordedRun."""
    names = [p["name"] for p in run.meta["parameters"]]
    if not set(PARAMETER_NAMES) <= set(names) or not run.count:
        raise TwinConfigError(f"{run.source}: run {run.label!r} ({run.meta['controller']}) has no estimates of "
                              f"{', '.join(PARAMETER_NAMES)}: record a run of diarc or iarc against the axis")
    estimates = run.final_estimates()
    final = {n: estimates[n] for n in PARAMETER_NAMES}
    if not all(math.isfinite(v) for v in final.values()):
        raise TwinConfigError(f"{run.source}: run {run.label!r} ends with estimates that are not numbers: {final}")
    data = session_to_data(run.session())
    data["motor"] = {**data["motor"], **final}
    controller = dict(data["controller"])
    bounds, initial = dict(controller["bounds"]), dict(controller["initial"])
    for name, value in final.items():
        if name in _SPREAD:
            lo, hi = (value * f for f in _SPREAD[name])
        else:
            lo, hi = value - _OFFSET_SPAN_N, value + _OFFSET_SPAN_N
        bounds[name] = [lo, hi]
        if not lo <= initial[name] <= hi:
            initial[name] = min(max(initial[name], lo), hi)
    controller["bounds"], controller["initial"] = bounds, initial
    data["controller"] = controller
    data["drive"] = {**data["drive"], "kind": "twin", "eds": "", "rated_force": None}
    data["bus"] = {**data["bus"], "interface": "virtual", "channel": "motor_twin"}
    try:
        session_from_data(data)
    except ConfigError as exc:
        raise TwinConfigError(f"{run.source}: the twin of run {run.label!r} is not a valid session: {exc}") from None
    return data, final


def write_twin_config(run, path: str) -> dict:
    data, final = twin_config(run)
    header = (f"# The twin of the axis recorded in {run.source} (run {run.label!r}, {run.meta['controller']}),\n"
              f"# made by motor-twin twin-config on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC.\n"
              f"# motor.mass/viscous/coulomb/offset are the run's final estimates; the controller's\n"
              f"# bounds are centred on them. `motor-twin compare {path}` predicts that axis.\n")
    with open(path, "w", encoding="utf-8") as f:
        f.write(header)
        yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None)
    return final
