"""The default Rerun layout of a session: tracking, estimates, controller internals, loop health.

Each view lists the entities of every run label, so the runs of ``compare`` overlay in
the same plots. Time-series views show a window that ends at the time cursor, so a live
session scrolls (the last ``window_s`` seconds); the full history stays one zoom away.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from motor_twin.telemetry import schema

WINDOW_S = 5.0


def _scrolling(window_s: float):
    return [rrb.VisibleTimeRange(schema.TIMELINE,
                                 start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
                                 end=rrb.TimeRangeBoundary.cursor_relative())]


def _plot(name: str, labels, paths, window_s: float) -> rrb.TimeSeriesView:
    contents = [f"/{label}/{path}" for label in labels for path in paths]
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents, time_ranges=_scrolling(window_s))


def default_blueprint(labels, parameter_names, window_s: float = WINDOW_S) -> rrb.Blueprint:
    labels = [schema.entity_label(x) for x in labels]
    tracking = rrb.Vertical(
        _plot("position [m]", labels, ["tracking/position_m"], window_s),
        _plot("tracking error z1 [um]", labels, ["tracking/z1_um"], window_s),
        _plot("z2 [m/s]", labels, ["tracking/z2_m_s"], window_s),
        name="tracking")
    estimates = rrb.Grid(
        *[_plot(f"{n}: estimate, truth, bounds", labels, [f"estimates/{n}/**"], window_s)
          for n in parameter_names],
        name="estimates")
    internals = rrb.Grid(
        _plot("force [N]: command, applied", labels, ["force_N"], window_s),
        _plot("dc_hat [N]", labels, ["internals/dc_hat_N"], window_s),
        _plot("prediction error eps [N]", labels, ["internals/eps_N"], window_s),
        _plot("covariance", labels, ["internals/gamma_trace", "internals/gamma_eig"], window_s),
        _plot("excitation", labels, ["internals/excitation", "internals/adapting"], window_s),
        # eq. (47) per window, logged when the run has finished (one point per cycle / move)
        rrb.TimeSeriesView(name="persistent excitation (47): condition number per cycle and move",
                           origin="/", contents=[f"/{label}/{schema.excitation_path(k, 'cond')}"
                                                 for label in labels for k in ("cycle", "move")]),
        name="controller internals")
    health = rrb.Vertical(
        # loop/** also picks up the extra channels a bus drive adds (bus load, lateness, ...)
        _plot("loop health: compute time [us] and drive channels", labels, ["loop/**"], window_s),
        rrb.TextLogView(name="events: drive state, faults, EMCY", origin="/",
                        contents=[f"/{label}/{schema.EVENTS}" for label in labels]),
        rrb.TextDocumentView(name="session", origin="/",
                             contents=[f"/{label}/{schema.SESSION_DOC}" for label in labels]),
        name="loop health")
    return rrb.Blueprint(
        rrb.Tabs(rrb.Horizontal(tracking, estimates, column_shares=[1, 1], name="tracking + estimates"),
                 internals, health, name="motor_twin"),
        rrb.TimePanel(timeline=schema.TIMELINE, play_state="following"),
        collapse_panels=True,
    )


def views_in_file(path) -> list[tuple[str, str]]:
    """(view class, display name) of every view in a saved blueprint (.rbl, or an .rrd that
    carries one), read back with Rerun's own reader: proof that the layout serializes and
    loads, without a viewer or a screenshot."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    views = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" not in batch.schema.names:
                continue
            kinds = batch.column("ViewBlueprint:class_identifier").to_pylist()
            names = batch.column("ViewBlueprint:display_name").to_pylist() \
                if "ViewBlueprint:display_name" in batch.schema.names else [[""]] * len(kinds)
            views.extend((k[0], n[0] if n else "") for k, n in zip(kinds, names))
    return views
