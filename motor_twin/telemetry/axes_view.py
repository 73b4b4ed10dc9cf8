"""What a Rerun recording of a multi-axis run holds beside its axes, and its layout.

Each axis streams its recorder under ``axes/<name>/...`` exactly as a one-axis run streams
under ``/<label>/...`` (rerun_sink, unchanged), so the reader finds every axis as a run of
its own. What the axes do together is computed by the loop each cycle from the positions it
measured (not what the controllers were given: under the gantry's mean/difference sync the
controllers see the mean), held in recorder channels, and streamed with the axes' batches
(``TogetherSender``), so a live viewer draws the trail and the contour error as the run goes:

- ``axes/info``: static JSON, the axes (name, node id, controller, entity path), the path
  and the gantry, read back by ``motor-twin inspect`` and ``report`` (logged before the
  first cycle, again at the end with the node ids and how the run ended);
- ``axes/xy/...``: the desired path (a 2-D line strip, mm), the measured point per cycle
  (a 2-D point, mm) and the contour error per cycle (um);
- ``axes/gantry/skew_um``: y1 - y2 per cycle (um).

The layout: one tab for the XY path or the gantry, one per axis (its tracking and its
estimates, as a one-axis overview), the controller internals and loop health of every
axis, and the session's text.
"""

from __future__ import annotations

import json

import numpy as np

import rerun as rr  # after motor_twin.telemetry has set RUST_LOG (see its __init__)
import rerun.blueprint as rrb

from motor_twin.control.path import XYPathCurve
from motor_twin.telemetry import schema
from motor_twin.telemetry.blueprint import _plot

INFO_FORMAT = "motor_twin.axes"
INFO_VERSION = 1
DESIRED_POINTS = 4000          # the desired path as a line strip: enough for a smooth circle
TRAIL_RADIUS_MM = 0.15         # the measured point: seen on a 100 mm path, the desired line still beside it


def axes_info(session, names: list[str], controllers: list[str], prefix: str = "") -> dict:
    """The static description of a multi-axis run: which entity tree is which axis.
    ``prefix``: the run's trees sit under it (``diarc/`` in a compare recording)."""
    node_ids = {a.name: a.drive.node_id for a in session.axes} if session.axes and all(
        getattr(a, "drive", None) is not None for a in session.axes) else {}
    info = {"format": INFO_FORMAT, "version": INFO_VERSION, "rate_hz": session.rate_hz,
            "axes": [{"name": n, "label": prefix + schema.axis_label(n), "controller": c, "node_id": node_ids.get(n)}
                     for n, c in zip(names, controllers)],
            "path": None, "gantry": None, "prefix": prefix}
    if session.path is not None:
        info["path"] = {"axes": list(session.path.axes), "kind": session.path.kind,
                        "method": "radial (exact)" if session.path.kind == "circle"
                        else "nearest point of the sampled path"}
    if session.gantry is not None:
        info["gantry"] = {"axes": list(session.gantry.axes), "sync": session.gantry.sync}
    return info


def log_axes_start(rec, session, names: list[str], controllers: list[str], prefix: str = "") -> None:
    """Before the first cycle: the axes' description, the desired XY path (so a live viewer
    draws it at once) and the styles of the per-cycle entities that ``TogetherSender``
    fills as the run goes. ``prefix``: as ``axes_info``'s."""
    p = "/" + prefix
    rec.log(f"{p}{schema.AXES_INFO}",
            rr.TextDocument(json.dumps(axes_info(session, names, controllers, prefix), indent=1)), static=True)
    if session.path is not None:
        curve = XYPathCurve(session.path)
        t = np.linspace(0.0, curve.duration_s, DESIRED_POINTS)
        desired = np.array([[curve.coordinate_at(tk, 0)[0], curve.coordinate_at(tk, 1)[0]] for tk in t])
        rec.log(f"{p}{schema.XY_DESIRED}", rr.LineStrips2D([desired * 1e3], colors=[schema.REFERENCE],
                                                          radii=[rr.Radius.ui_points(5.0)]), static=True)
        rec.log(f"{p}{schema.XY_ACTUAL}", rr.Points2D.from_fields(colors=[schema.RUN_COLORS["diarc"]]), static=True)
        rec.log(f"{p}{schema.XY_CONTOUR}", rr.SeriesLines(names="contour error [um]", colors=[schema.MARK],
                                                         aggregation_policy="MinMax"), static=True)
    if session.gantry is not None:
        rec.log(f"{p}{schema.GANTRY_SKEW}", rr.SeriesLines(names="skew y1 - y2 [um]", colors=[schema.MARK],
                                                          aggregation_policy="MinMax"), static=True)


def log_axes_end(rec, session, result, node_ids: dict[str, int], prefix: str = "") -> None:
    """After the run: the axes' description again, now with each node id and how the run
    ended (the per-cycle path, contour error and skew went out while it ran)."""
    names = result.names
    controllers = [result.report["axes"][n]["controller"] for n in names]
    info = axes_info(session, names, controllers, prefix)
    for entry in info["axes"]:
        entry["node_id"] = node_ids.get(entry["name"])
    info["ended"] = result.report.get("ended", "completed")
    rec.log(f"/{prefix}{schema.AXES_INFO}", rr.TextDocument(json.dumps(info, indent=1)), static=True)


class TogetherSender:
    """The part of a ``RerunStreamer``'s batches that is what the axes do together: the
    recorder channels the multi-axis loop fills per cycle (``schema.XY_*_CHANNEL``,
    ``GANTRY_SKEW_CHANNEL``) sent, from whichever axis's recorder holds them, to the XY
    point (mm), the contour error (um) and the skew (um). A live viewer gets the rows the
    streamer picks for it (the contour error and skew keep each block's peak)."""

    channels = frozenset({schema.XY_X_CHANNEL, schema.XY_Y_CHANNEL, schema.XY_CONTOUR_CHANNEL,
                          schema.GANTRY_SKEW_CHANNEL})

    def __init__(self, prefix: str = ""):
        self.p = "/" + prefix          # as axes_info's: a compare recording's controller

    def send(self, rec, recorder, start: int, stop: int, index_of, rows_of) -> None:
        held, p = recorder.channels, self.p
        if schema.XY_CONTOUR_CHANNEL in held:
            x, y = recorder.view(schema.XY_X_CHANNEL, start, stop), recorder.view(schema.XY_Y_CHANNEL, start, stop)
            err = recorder.view(schema.XY_CONTOUR_CHANNEL, start, stop)
            rows = rows_of(err)
            rec.send_columns(f"{p}{schema.XY_ACTUAL}", index_of(rows),
                             rr.Points2D.columns(positions=np.stack([x[rows], y[rows]], axis=1) * 1e3,
                                                 radii=np.full(len(err[rows]), TRAIL_RADIUS_MM)))
            rec.send_columns(f"{p}{schema.XY_CONTOUR}", index_of(rows), rr.Scalars.columns(scalars=err[rows] * 1e6))
        if schema.GANTRY_SKEW_CHANNEL in held:
            skew = recorder.view(schema.GANTRY_SKEW_CHANNEL, start, stop)
            rows = rows_of(skew)
            rec.send_columns(f"{p}{schema.GANTRY_SKEW}", index_of(rows), rr.Scalars.columns(scalars=skew[rows] * 1e6))


def _axis_tab(name: str, label: str, parameter_names, z1_range=None):
    """One axis: position against desired, z1 with its marks, force; the estimate errors."""
    position = _plot(f"{name}: position [m], desired (white)", [label], ["tracking/position_m"])
    z1 = rrb.TimeSeriesView(
        name=f"{name}: z1 [um]; +-1 count grey, +-e_F red, e_M o, faults x", origin="/",
        contents=[f"/{label}/{p}" for p in ("tracking/z1_um", schema.Z1_BAND, schema.Z1_MARKS, schema.Z1_PEAK,
                                            schema.EVENT_MARKS)],
        plot_legend=rrb.PlotLegend(visible=False),
        **({"axis_y": rrb.ScalarAxis(range=z1_range)} if z1_range is not None else {}))
    force = _plot(f"{name}: force [N], command (colour) and applied (white)", [label], ["force_N"])
    left = rrb.Vertical(position, z1, force, row_shares=[1, 2, 1])
    if not parameter_names:
        return rrb.Horizontal(left, name=f"axis {name}")
    right = rrb.Vertical(*[_plot(f"{name}: {n} estimate error [% of truth]", [label], [schema.error_path(n)])
                           for n in parameter_names])
    return rrb.Horizontal(left, right, column_shares=[3, 2], name=f"axis {name}")


def axes_blueprint(names: list[str], parameter_names, path_axes=None, gantry_axes=None, active_tab: int = 0,
                   z1_ranges: dict | None = None, bus: bool = False) -> rrb.Blueprint:
    """The layout of a multi-axis recording. ``path_axes``: the XY pair, if any;
    ``gantry_axes``: Y1 and Y2, if any; ``z1_ranges``: {axis label: (lo, hi) um}; ``bus``:
    the run went over the bus (each node's bus load beside its control step)."""
    return _blueprint(axes_tabs(names, parameter_names, path_axes, gantry_axes, z1_ranges, bus), active_tab)


def compare_blueprint(kinds: list[str], names: list[str], parameter_names, path_axes=None, gantry_axes=None,
                      z1_ranges: dict | None = None, bus: bool = False) -> rrb.Blueprint:
    """The layout of a compare of a multi-axis session: a tab per controller, holding the
    tabs of its run (its trees under ``<controller>/axes/...``)."""
    return _blueprint([rrb.Tabs(*axes_tabs(names, parameter_names, path_axes, gantry_axes, z1_ranges, bus,
                                           prefix=f"{kind}/"), name=kind) for kind in kinds])


def _blueprint(tabs, active_tab: int = 0) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=active_tab, name="motor_twin axes"),
        rrb.TimePanel(timeline=schema.TIMELINE, play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def axes_tabs(names: list[str], parameter_names, path_axes=None, gantry_axes=None, z1_ranges: dict | None = None,
              bus: bool = False, prefix: str = "") -> list:
    """The tabs of one multi-axis run (``axes_blueprint``'s arguments); ``prefix``: where its
    trees sit (a compare's ``diarc/``)."""
    labels = [prefix + schema.axis_label(n) for n in names]
    p = "/" + prefix
    tabs = []
    if path_axes:
        # a spatial view: equal scales on both axes, so a circle is drawn as a circle
        path = rrb.Spatial2DView(
            name=f"XY path [mm]: desired (white), measured {path_axes[0]}, {path_axes[1]} (blue); y drawn downward",
            origin="/", contents=[f"{p}{schema.XY_DESIRED}", f"{p}{schema.XY_ACTUAL}"],
            time_ranges=[rrb.VisibleTimeRange(schema.TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                              end=rrb.TimeRangeBoundary.cursor_relative())])
        contour = rrb.TimeSeriesView(name="contour error [um]: distance of the measured point to the path",
                                     origin="/", contents=[f"{p}{schema.XY_CONTOUR}"],
                                     plot_legend=rrb.PlotLegend(visible=False))
        z1s = rrb.Vertical(*[_plot(f"{n}: z1 [um] (per-axis error)", [prefix + schema.axis_label(n)],
                                   ["tracking/z1_um"])
                             for n in path_axes])
        tabs.append(rrb.Horizontal(path, rrb.Vertical(contour, z1s, row_shares=[1, 2]), column_shares=[1, 1],
                                   name="XY path"))
    if gantry_axes:
        skew = rrb.TimeSeriesView(name=f"gantry skew {gantry_axes[0]} - {gantry_axes[1]} [um] (measured)",
                                  origin="/", contents=[f"{p}{schema.GANTRY_SKEW}"],
                                  plot_legend=rrb.PlotLegend(visible=False))
        positions = rrb.Vertical(*[_plot(f"{n}: position [m], desired (white)", [prefix + schema.axis_label(n)],
                                         ["tracking/position_m"]) for n in gantry_axes])
        tabs.append(rrb.Vertical(skew, positions, row_shares=[1, 1], name="gantry skew"))
    tabs += [_axis_tab(n, label, parameter_names, (z1_ranges or {}).get(label)) for n, label in zip(names, labels)]
    internals = rrb.Grid(
        *[_plot(f"{n}: dc_hat [N]", [label], ["internals/dc_hat_N"]) for n, label in zip(names, labels)],
        *[_plot(f"{n}: prediction error eps [N]", [label], ["internals/eps_N"]) for n, label in zip(names, labels)],
        grid_columns=len(names), name="controller internals")
    health = rrb.Vertical(
        rrb.Grid(*[_plot(f"{n}: control step [us]", [label], ["loop/compute_us"]) for n, label in zip(names, labels)],
                 *([_plot(f"{n}: bus load [%]", [label], ["loop/bus_load_pct"]) for n, label in zip(names, labels)]
                   if bus else []),
                 grid_columns=len(names)),
        rrb.TextLogView(name="events: drive state, faults, EMCY", origin="/",
                        contents=[f"/{label}/{schema.EVENTS}" for label in labels]),
        row_shares=[2, 1], name="loop health")
    session = rrb.Vertical(
        rrb.TextDocumentView(name="results", origin="/", contents=[f"/{schema.RESULTS_DOC}"]),
        rrb.Horizontal(*[rrb.TextDocumentView(name=f"{n}: session", origin="/",
                                              contents=[f"/{label}/{schema.SESSION_TEXT}"])
                         for n, label in zip(names, labels)]),
        row_shares=[1, 3], name="session")
    tabs += [internals, health, session]
    return tabs


def axes_layout(session, names: list[str], parameter_names, bus: bool = False):
    """The blueprint as RerunTelemetry asks for it: given the z1 ranges known at the end."""
    path_axes = list(session.path.axes) if session.path is not None else None
    gantry_axes = list(session.gantry.axes) if session.gantry is not None else None

    def layout(z1_ranges=None):
        return axes_blueprint(names, parameter_names, path_axes, gantry_axes, z1_ranges=z1_ranges, bus=bus)
    return layout


def compare_layout(session, kinds: list[str], names: list[str], parameter_names, bus: bool = False):
    """``axes_layout`` for a compare: a tab per controller."""
    path_axes = list(session.path.axes) if session.path is not None else None
    gantry_axes = list(session.gantry.axes) if session.gantry is not None else None

    def layout(z1_ranges=None):
        return compare_blueprint(kinds, names, parameter_names, path_axes, gantry_axes, z1_ranges=z1_ranges, bus=bus)
    return layout

