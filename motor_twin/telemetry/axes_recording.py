"""Reading back what a multi-axis recording holds beside its axes (``telemetry/axes_view``):
the axes' description, the XY path's contour error and the gantry's skew per cycle, and
their figures, computed from the recorded series as the run computed them from its own
(rms and largest magnitude: ``runtime/axes.contour_summary`` and ``skew_report``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motor_twin.telemetry import schema
from motor_twin.telemetry.recording import RecordingError, _is_scalars, _batch_scalars, _text


@dataclass
class RecordedAxes:
    """The together-part of a multi-axis recording (None: a one-axis recording)."""
    info: dict
    contour_error_m: np.ndarray | None       # per cycle, in cycle order
    skew_m: np.ndarray | None
    desired_mm: np.ndarray | None = None     # (points, 2) of the desired XY path
    actual_mm: np.ndarray | None = None      # (cycles, 2): the measured point
    prefix: str = ""                          # "" for a run; "diarc/" for a controller of a compare

    def axis_name(self, label: str) -> str | None:
        """The axis whose entity tree is ``label`` (``axes/x`` -> ``x``)."""
        for a in self.info["axes"]:
            if a["label"] == label:
                return a["name"]
        return None

    def summary(self) -> dict:
        """The report's ``contour`` and ``gantry`` entries, from the recorded series."""
        out = {}
        path, gantry = self.info.get("path"), self.info.get("gantry")
        if path and self.contour_error_m is not None and len(self.contour_error_m):
            e = self.contour_error_m
            out["contour"] = {**path, "rms_m": float(np.sqrt(np.mean(e * e))), "max_m": float(e.max())}
        if gantry and self.skew_m is not None and len(self.skew_m):
            s = self.skew_m
            out["gantry"] = {**gantry, "rms_m": float(np.sqrt(np.mean(s * s))), "max_m": float(np.abs(s).max())}
        return out


def read_axes(path: str | Path) -> RecordedAxes | None:
    """The together-part of the recording at ``path`` (of a compare recording, the first
    controller's); None when it holds none (a one-axis run)."""
    found = read_axes_all(path)
    return found[0] if found else None


def read_axes_all(path: str | Path) -> list[RecordedAxes]:
    """Every together-part of the recording at ``path``, in the order they were logged: one
    for a run, one per controller for a compare (under ``<controller>/axes/...``). Reads
    only those entities."""
    from rerun.chunk import RrdReader

    suffixes = (schema.AXES_INFO, schema.XY_CONTOUR, schema.GANTRY_SKEW, schema.XY_DESIRED, schema.XY_ACTUAL)
    reader = RrdReader(Path(path))
    ours = [s for s in reader.recordings() if s.application_id == schema.APPLICATION_ID]
    if not ours:
        return []
    batches: dict[str, dict[str, list]] = {}           # prefix -> suffix -> batches
    for chunk in reader.stream(store=ours[0]):
        entity = chunk.entity_path
        for suffix in suffixes:
            if entity.endswith("/" + suffix):
                prefix = entity[1:len(entity) - len(suffix)]
                batches.setdefault(prefix, {}).setdefault(suffix, []).append(chunk.to_record_batch())
                break
    out = []
    for prefix, got in batches.items():
        info_batches = got.get(schema.AXES_INFO)
        if not info_batches:
            continue
        try:
            info = json.loads(_text(info_batches[-1], "TextDocument:text"))
        except (KeyError, IndexError, ValueError):
            raise RecordingError(f"{path}: /{prefix}{schema.AXES_INFO}: the axes' description is not "
                                 f"readable") from None
        out.append(RecordedAxes(info, _series(got.get(schema.XY_CONTOUR), 1e-6),
                                _series(got.get(schema.GANTRY_SKEW), 1e-6), _strip(got.get(schema.XY_DESIRED)),
                                _points(got.get(schema.XY_ACTUAL)), prefix))
    return out


def _series(batches, scale: float) -> np.ndarray | None:
    """A per-cycle Scalars entity in cycle order, times ``scale`` (um back to m)."""
    if not batches:
        return None
    cyc, vals = [], []
    for b in batches:
        if _is_scalars(b):
            c, v = _batch_scalars(b)
            cyc.append(c)
            vals.append(v)
    if not cyc:
        return None
    cycle, values = np.concatenate(cyc), np.concatenate(vals)
    return values[np.argsort(cycle, kind="stable")] * scale


def _strip(batches) -> np.ndarray | None:
    for b in batches or []:
        if "LineStrips2D:strips" in b.schema.names:
            strip = b.column("LineStrips2D:strips").to_pylist()[0][0]
            return np.array(strip, dtype=float)
    return None


def _points(batches) -> np.ndarray | None:
    cyc, pts = [], []
    for b in batches or []:
        if "Points2D:positions" in b.schema.names and schema.CYCLE in b.schema.names:
            cyc.append(b.column(schema.CYCLE).to_numpy())
            pts.append(np.array([p[0] for p in b.column("Points2D:positions").to_pylist()], dtype=float))
    if not cyc:
        return None
    cycle, points = np.concatenate(cyc), np.concatenate(pts)
    return points[np.argsort(cycle, kind="stable")]


def axis_run_label(run, axes) -> str:
    """A multi-axis run's row as the run printed it (``x (diarc)``); else the run's label.
    ``axes``: the recording's ``RecordedAxes`` (one, a list of them, or None)."""
    found = axes if isinstance(axes, list) else [axes] if axes is not None else []
    for one in found:
        name = one.axis_name(run.label)
        if name:
            return f"{name} ({run.meta['controller']})"
    return run.label


def summary_lines(report: dict) -> list[str]:
    """The lines of what the axes do together: the XY path's contour error, the gantry's skew."""
    out = []
    c = report.get("contour")
    if c:
        out.append(f"contour error ({c['axes'][0]}, {c['axes'][1]} on the {c['kind'].replace('_', ' ')}, "
                   f"{c['method']}): rms {c['rms_m'] * 1e6:.2f} um, max {c['max_m'] * 1e6:.2f} um")
    g = report.get("gantry")
    if g:
        out.append(f"gantry skew {g['axes'][0]} - {g['axes'][1]} (sync {g['sync']}): rms {g['rms_m'] * 1e6:.2f} um, "
                   f"max {g['max_m'] * 1e6:.2f} um")
    return out
