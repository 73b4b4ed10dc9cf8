"""The session of a run as a few lines a person reads (not the raw JSON of the config):
for the Rerun text view (Markdown) and the HTML report. Input: the session metadata a
recording carries (``meta``, see rerun_sink), optionally the end-of-run summary."""

from __future__ import annotations

import math

_TRAJECTORY_KEYS = {
    "point_to_point": (("distance", "m"), ("v_max", "m/s"), ("a_max", "m/s^2"), ("dwell_s", "s"), ("cycles", "")),
    "sine": (("amplitude", "m"), ("frequency_hz", "Hz"), ("cycles", "")),
    "multisine": (("amplitudes", "m"), ("frequencies_hz", "Hz")),
}


def _num(value) -> str:
    if isinstance(value, float):
        return "-" if not math.isfinite(value) else f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_num(v) for v in value)
    return str(value)


def _disturbance(d: dict) -> str:
    kind = d.get("kind")
    if kind == "step":
        return f"step {_num(d.get('value'))} N at {_num(d.get('at_s'))} s"
    if kind == "sine":
        return f"sine {_num(d.get('amplitude'))} N at {_num(d.get('frequency_hz'))} Hz"
    if kind == "random":
        return f"random {_num(d.get('amplitude'))} N rms, {_num(d.get('bandwidth_hz'))} Hz band"
    return f"{kind} {_num(d.get('value'))} N"


def session_facts(meta: dict, summary: dict | None = None) -> list[tuple[str, str]]:
    """(what, value) pairs, in reading order."""
    cfg = meta.get("config", {})
    motor, ctrl, traj = cfg.get("motor", {}), cfg.get("controller", {}), cfg.get("trajectory", {})
    drive, bus = cfg.get("drive", {}), cfg.get("bus", {})
    facts = [("run", meta.get("label", "")), ("controller", meta.get("controller", "")),
             ("rate", f"{_num(meta.get('rate_hz'))} Hz"),
             ("cycles planned", f"{meta.get('cycles_planned')} ({meta.get('cycles_planned', 0) / meta['rate_hz']:g} s)"
              if meta.get("rate_hz") else str(meta.get("cycles_planned")))]
    if summary:
        state = "completed" if summary.get("completed") else f"ended early: {summary.get('ended_by') or 'raised'}"
        facts.append(("cycles run", f"{summary.get('cycles')}, {state}"))
        if summary.get("wall_s"):
            facts.append(("wall time", f"{summary['wall_s']:.2f} s"))
    kind = traj.get("kind", "")
    keys = _TRAJECTORY_KEYS.get(kind, ())
    facts.append(("trajectory", kind + (": " + ", ".join(f"{k} {_num(traj[k])} {u}".rstrip() for k, u in keys
                                                          if k in traj) if keys else "")
                  + (f" (file {traj['file']})" if traj.get("file") else "")))
    facts.append(("clock", str(cfg.get("clock", ""))))
    if drive:
        facts.append(("drive", f"{drive.get('kind')} node {drive.get('node_id')} on {bus.get('interface')} "
                               f"{bus.get('channel')} at {_num(bus.get('bitrate', 0) / 1e6)} Mbit/s"))
    if motor:
        facts.append(("motor (truth)", f"{motor.get('model')}: mass {_num(motor.get('mass'))} kg, viscous "
                                       f"{_num(motor.get('viscous'))} N s/m, Coulomb {_num(motor.get('coulomb'))} N, "
                                       f"offset {_num(motor.get('offset'))} N, friction {motor.get('friction_model')}"))
        extra = []
        if motor.get("ripple", {}).get("amplitude"):
            extra.append(f"ripple {_num(motor['ripple']['amplitude'])} N per {_num(motor['ripple']['period'])} m")
        for d in motor.get("disturbances") or []:
            extra.append(_disturbance(d))
        if motor.get("payload_change"):
            pc = motor["payload_change"]
            extra.append(f"payload change to {_num(pc.get('mass'))} kg at {_num(pc.get('at_s'))} s")
        if extra:
            facts.append(("disturbances", "; ".join(extra)))
    if cfg.get("encoder"):
        facts.append(("encoder", f"{_num(cfg['encoder']['resolution'] * 1e6)} um per count"))
    if ctrl:
        gains = ", ".join(f"{k} {_num(ctrl[k])}" for k in ("k1", "k2", "ks2", "gamma_d", "dc_max") if k in ctrl)
        facts.append(("gains", gains))
        est = ctrl.get("estimator", {})
        if est and meta.get("controller") != "pid":
            facts.append(("estimator", f"{est.get('kind')}, filter {_num(est.get('filter_hz'))} Hz, forgetting "
                                       f"{_num(est.get('forgetting'))}, adapts above {_num(est.get('min_speed'))} m/s"))
    return facts


def parameter_rows(meta: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): each estimated parameter with its unit, bounds and initial estimate."""
    initial = meta.get("config", {}).get("controller", {}).get("initial", {})
    truth = meta.get("config", {}).get("motor", {})
    rows = [[p["name"], p.get("unit", ""), _num(p["lo"]), _num(p["hi"]), _num(initial.get(p["name"], math.nan)),
             _num(truth.get(p["name"], math.nan))] for p in meta.get("parameters", [])]
    return ["parameter", "unit", "min", "max", "initial", "truth (twin)"], rows


def session_markdown(meta: dict, summary: dict | None = None) -> str:
    from motor_twin.telemetry.tables import markdown

    label, kind = meta.get("label", ""), meta.get("controller", "")
    lines = [f"## {label if label == kind else f'{label}: {kind}'} at {_num(meta.get('rate_hz'))} Hz", ""]
    lines += [f"- **{what}**: {value}" for what, value in session_facts(meta, summary)]
    header, rows = parameter_rows(meta)
    if rows:
        lines += ["", "### Parameters", "", markdown(header, rows)]
    lines += ["", "The full resolved configuration is the JSON document at `session` in the same entity tree."]
    return "\n".join(lines)
