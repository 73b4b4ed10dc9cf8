"""``motor-twin report``: one self-contained HTML page from recordings, to hand a colleague.

The page holds everything inline (CSS, plots as SVG; no script, no fetch): the metrics
table of every run, each run's session, z1 with its +-1 count band, e_F and e_M, the
estimates against their truth and bounds and their error in %, force command and applied
force, control-step time, bus load and lateness, and the events with faults first. Runs
from several recordings sit side by side. ``--png DIR`` writes the same plots as PNGs.
"""

from __future__ import annotations

import datetime as _dt
import html
import re
from pathlib import Path

import numpy as np

from motor_twin.telemetry import schema
from motor_twin.telemetry.plots import Figure, page_head, to_png, to_svg
from motor_twin.telemetry.session_text import parameter_rows, session_facts
from motor_twin.telemetry.tables import metric_table

REF = (40, 40, 40)          # desired position, truth, applied force: dark on the white page
BOUNDS = (150, 150, 150)
MARK = (220, 30, 30)


class Report:
    """The figures and tables of one report, from :class:`RecordedRun` objects."""

    def __init__(self, runs, labels: list[str], standing=None, axes: dict | None = None):
        self.runs = runs
        self.labels = labels
        # {recording path: [RecordedAxes]} of the multi-axis recordings (telemetry/axes_recording):
        # one for a run, one per controller for a compare
        self.axes = {path: found for path, found in (axes or {}).items() if found}
        self.colors = []
        for i, r in enumerate(runs):      # the controller's colour, unless a run before took it
            color = schema.run_color(r.label, r.meta.get("controller"), i)
            spare = (c for c in schema.SPARE_COLORS if c not in self.colors)
            self.colors.append(color if color not in self.colors else next(spare, color))
        self.reports = [r.report() for r in runs]
        # where each run's session stands against its axis: (header, rows, note) or None, from
        # the caller (the health store is read above this room)
        self.standings = [standing(r, rep) if standing else None for r, rep in zip(runs, self.reports)]
        self.counts = [r.count for r in runs]
        # a long run is plotted from its min/max per pixel column, never whole in memory
        self.runs = runs = [r.decimated() for r in runs]
        self.sections: list[tuple[str, list[tuple[str, Figure]]]] = []
        self._build()

    # ------------------------------------------------------------------ figures

    def _build(self) -> None:
        if self.axes:
            self._build_axes()
            return
        self.sections.append(("Tracking error z1", [self._z1(i) for i in range(len(self.runs))]))
        names = [n for n in _parameter_names(self.runs)]
        if names:
            figs = []
            for n in names:
                figs.append((f"error_{n}", self._estimate_error(n)))
                figs.append((f"estimate_{n}", self._estimate_value(n)))
            self.sections.append(("Parameter estimates", figs))
        self.sections.append(("Force", [self._force(i) for i in range(len(self.runs))]))
        self.sections.append(("Loop health", self._health()))

    def _build_axes(self) -> None:
        """A multi-axis recording: what the axes do together first (the XY path and its
        contour error, the gantry's skew), then a section per axis, then loop health."""
        for path, found in self.axes.items():
            for axes in found:
                stem = f"{Path(path).stem}: " if len(self.axes) > 1 else ""
                stem += f"{axes.prefix.rstrip('/')}: " if axes.prefix else ""
                figs = self._xy(axes, stem) + self._skew(axes, stem)
                if figs:
                    self.sections.append((f"{stem}What the axes do together", figs))
        names = _parameter_names(self.runs)
        for i, run in enumerate(self.runs):
            entry = next((a for axes in self.axes.get(run.source, []) for a in axes.info["axes"]
                          if a["label"] == run.label), None)
            node = f", node {entry['node_id']}" if entry and entry.get("node_id") is not None else ""
            figs = [self._z1(i), self._force(i)]
            for n in names:
                if n in run.estimates:
                    figs.append((f"error_{n}_{_slug(self.labels[i])}", self._estimate_error(n, only=i)))
            self.sections.append((f"Axis {self.labels[i]}{node}", figs))
        self.sections.append(("Loop health", self._health()))

    def _xy(self, axes, stem: str) -> list[tuple[str, Figure]]:
        path = axes.info.get("path")
        if not path or axes.actual_mm is None or axes.contour_error_m is None:
            return []
        fig = Figure(f"XY path: desired (dashed), measured {path['axes'][0]}, {path['axes'][1]}",
                     f"{path['axes'][1]} [mm]", x_label=f"{path['axes'][0]} [mm]", width=420, height=420,
                     equal_scale=True)
        if axes.desired_mm is not None:
            fig.add(axes.desired_mm[:, 0], axes.desired_mm[:, 1], REF, kind="path", width=2.4, dashed=True)
        trail = axes.actual_mm[np.unique(np.linspace(0, len(axes.actual_mm) - 1, 2000).astype(int))]
        fig.add(trail[:, 0], trail[:, 1], schema.RUN_COLORS["diarc"], kind="path", width=1.2)
        c = axes.summary()["contour"]
        err = Figure(f"contour error [um] (distance to the path): rms {c['rms_m'] * 1e6:.2f}, "
                     f"max {c['max_m'] * 1e6:.2f}", "contour error [um]")
        t = np.arange(len(axes.contour_error_m)) / axes.info["rate_hz"]
        err.add(t, axes.contour_error_m * 1e6, MARK, width=1.2)
        return [(_slug(stem + "xy_path"), fig), (_slug(stem + "contour_error"), err)]

    def _skew(self, axes, stem: str) -> list[tuple[str, Figure]]:
        g = axes.info.get("gantry")
        if not g or axes.skew_m is None:
            return []
        s = axes.summary()["gantry"]
        fig = Figure(f"gantry skew {g['axes'][0]} - {g['axes'][1]} [um] (sync {g['sync']}): rms "
                     f"{s['rms_m'] * 1e6:.2f}, max {s['max_m'] * 1e6:.2f}", "skew [um]")
        t = np.arange(len(axes.skew_m)) / axes.info["rate_hz"]
        fig.add(t, axes.skew_m * 1e6, MARK, width=1.2)
        return [(_slug(stem + "gantry_skew"), fig)]

    def _t(self, i: int) -> np.ndarray:
        return self.runs[i].t_s

    def _z1(self, i: int) -> tuple[str, Figure]:
        run, label, m = self.runs[i], self.labels[i], self.reports[i]["metrics"]
        t, z1 = self._t(i), run.signals["z1_m"] * 1e6
        count_um = run.meta["config"]["encoder"]["resolution"] * 1e6
        fig = Figure(f"{label}: z1 [um]; grey +-1 count, red +-e_F, o e_M, x faults", "z1 [um]")
        fig.add(t, z1, self.colors[i], width=1.2)
        if len(t):
            ends = np.array([t[0], t[-1]])
            fig.add(ends, np.array([count_um, count_um]), BOUNDS, width=1.2)
            fig.add(ends, -np.array([count_um, count_um]), BOUNDS, width=1.2)
            last = t >= run.summary["last_cycle_start_s"]
            t_last = np.array([t[last][0] if last.any() else t[0], t[-1]])
            e_f = m["e_final_max_m"] * 1e6
            fig.add(t_last, np.array([e_f, e_f]), MARK, width=1.6)
            fig.add(t_last, np.array([-e_f, -e_f]), MARK, width=1.6)
            k = int(np.argmax(np.abs(z1)))
            fig.add(t[k:k + 1], z1[k:k + 1], MARK, kind="circle")
            rows = [k for k, level, text in run.events if _is_alarm(level, text) and k < len(t)]
            if rows:
                fig.add(t[rows], z1[rows], MARK, kind="cross")
        return f"z1_{_slug(label)}", fig

    def _estimate_error(self, name: str, only: int | None = None) -> Figure:
        """Every run's error in one figure; ``only``: that run's alone (an axis's section)."""
        title = f"{self.labels[only]}: {name}" if only is not None else name
        fig = Figure(f"{title}: estimate error [% of truth]", "error [%]")
        for i, run in enumerate(self.runs):
            if name not in run.estimates or (only is not None and i != only):
                continue
            truth, est = run.truth[name], run.estimates[name]
            if not np.isfinite(truth).all():
                continue
            p = next(p for p in run.meta["parameters"] if p["name"] == name)
            ref = np.where(truth != 0, np.abs(truth), p["hi"] - p["lo"])
            fig.add(self._t(i), 100.0 * (est - truth) / ref, self.colors[i], label=self.labels[i],
                    width=schema.line_width(i) * 0.6)
        if fig.empty:
            fig.note = "no truth known (a real drive): see the estimate beside"
        return fig

    def _estimate_value(self, name: str) -> Figure:
        unit = schema.parameter_unit(name)
        fig = Figure(f"{name} [{unit}]: estimate, truth (dashed), bounds (grey)", f"{name} [{unit}]")
        for i, run in enumerate(self.runs):
            if name not in run.estimates:
                continue
            t = self._t(i)
            p = next(p for p in run.meta["parameters"] if p["name"] == name)
            if len(t):
                ends = np.array([t[0], t[-1]])
                fig.add(ends, np.array([p["lo"], p["lo"]]), BOUNDS)
                fig.add(ends, np.array([p["hi"], p["hi"]]), BOUNDS)
            fig.add(t, run.estimates[name], self.colors[i], label=self.labels[i], width=schema.line_width(i) * 0.6)
            if np.isfinite(run.truth[name]).all():
                fig.add(t, run.truth[name], REF, kind="step", width=1.2, dashed=True)
        return fig

    def _force(self, i: int) -> tuple[str, Figure]:
        run, label = self.runs[i], self.labels[i]
        fig = Figure(f"{label}: force [N]", "force [N]")
        fig.add(self._t(i), run.signals["force_cmd_N"], self.colors[i], label="command", width=2.6)
        fig.add(self._t(i), run.signals["force_applied_N"], REF, label="applied", width=0.9)
        return f"force_{_slug(label)}", fig

    def _health(self) -> list[tuple[str, Figure]]:
        out = []
        for key, title, axis in (("compute_us", "control step [us]", "compute [us]"),
                                 ("bus_load_pct", "bus load [%]", "load [%]"),
                                 ("lateness_us", "lateness [us] (realtime clock)", "lateness [us]"),
                                 ("missed_cycles", "missed cycles [count] (realtime clock)", "missed [count]")):
            fig = Figure(title, axis)
            for i, run in enumerate(self.runs):
                values = run.signals.get(key, run.channels.get(key))
                if values is not None and len(values):
                    fig.add(self._t(i), values, self.colors[i], label=self.labels[i], width=1.0)
            if not fig.empty:
                out.append((_slug(key), fig))
        return out

    # ------------------------------------------------------------------ outputs

    def write_pngs(self, directory: Path) -> list[Path]:
        directory.mkdir(parents=True, exist_ok=True)
        paths = []
        for _, figs in self.sections:
            for name, fig in figs:
                path = directory / f"{name}.png"
                to_png(fig, path)
                paths.append(path)
        return paths

    def html(self, command: str = "") -> str:
        h = html.escape
        header, rows = metric_table(self.reports, self.labels)
        parts = [_HEAD,
                 "<h1>motor_twin report</h1>",
                 f"<p class=\"meta\">{h(', '.join(sorted({r.source for r in self.runs})))} &middot; "
                 f"{len(self.runs)} run{'s' if len(self.runs) != 1 else ''} &middot; written "
                 f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}"
                 + (f" by <code>{h(command)}</code>" if command else "") + "</p>",
                 "<h2>Results</h2>", _table(header, rows, first_left=True),
                 "<p class=\"note\">e_M = max |z1|, e_F = max |z1| over the last motion cycle, e_rms = rms z1, "
                 "c_u = rms(u<sub>k</sub> &minus; u<sub>k&minus;1</sub>) / rms(u); parameter errors in % of the "
                 "truth at the end of the run (&ndash; where unknown).</p>"]
        for path, found in self.axes.items():
            from motor_twin.telemetry.axes_recording import summary_lines

            for axes in found:
                stem = f"{Path(path).stem}: " if len(self.axes) > 1 else ""
                stem += f"{axes.prefix.rstrip('/')}: " if axes.prefix else ""
                parts += [f"<p class=\"together\">{h(stem + line)}</p>" for line in summary_lines(axes.summary())]
        if any(self.standings):
            parts.append("<h2>Against its axis</h2><div class=\"cols\">")
            for label, st in zip(self.labels, self.standings):
                if st is None:
                    continue
                title, header, rows, note = st
                parts.append(f"<section class=\"card\"><h3>{h(label)}: {h(title)}</h3>"
                             + (_table(header, rows, first_left=True) if rows else "")
                             + (f"<p class=\"note\">{h(note)}</p>" if note else "") + "</section>")
            parts.append("</div>")
        ended = [(label, r, n) for label, r, n in zip(self.labels, self.runs, self.counts) if not r.summary.get("completed")]
        for label, r, n in ended:
            parts.append(f"<p class=\"fault\">{h(label)} ended early ({h(r.summary.get('ended_by') or 'raised')}): "
                         f"its figures cover the {n} cycles up to there.</p>")
        ident = 0
        for title, figs in self.sections:
            parts.append(f"<h2>{h(title)}</h2><div class=\"plots\">")
            for _, fig in figs:
                ident += 1
                parts.append(f"<figure>{to_svg(fig, str(ident))}</figure>")
            parts.append("</div>")
        parts.append("<h2>Events</h2>" + self._events_html())
        parts.append("<h2>Sessions</h2><div class=\"cols\">")
        for label, run in zip(self.labels, self.runs):
            facts = "".join(f"<dt>{h(k)}</dt><dd>{h(v)}</dd>" for k, v in session_facts(run.meta, run.summary))
            ph, pr = parameter_rows(run.meta)
            parts.append(f"<section class=\"card\"><h3>{h(label)}</h3><dl>{facts}</dl>"
                         + (_table(ph, pr, first_left=True) if pr else "") + "</section>")
        parts.append("</div>")
        parts.append("</body></html>\n")
        return "\n".join(parts)

    def _events_html(self) -> str:
        h = html.escape
        out = ["<div class=\"cols\">"]
        for i, (label, run) in enumerate(zip(self.labels, self.runs)):
            t = self._t(i)
            rows = []
            for k, level, text in run.events:
                when = f"{t[k]:.4f}" if k < len(t) else (f"{t[-1]:.4f}+" if len(t) else "-")
                cls = " class=\"fault\"" if _is_alarm(level, text) else ""
                rows.append(f"<tr{cls}><td>{when}</td><td>{h(level)}</td><td class=\"l\">{h(text)}</td></tr>")
            body = "".join(rows) or "<tr><td colspan=\"3\" class=\"l\">no events</td></tr>"
            out.append(f"<section class=\"card\"><h3>{h(label)}</h3><table><tr><th>t [s]</th><th>level</th>"
                       f"<th class=\"l\">event</th></tr>{body}</table></section>")
        out.append("</div>")
        return "".join(out)


def _is_alarm(level: str, text: str) -> bool:
    return level in ("WARN", "ERROR", "CRITICAL") or "quick stop" in text.lower() or "EMCY" in text


def _parameter_names(runs) -> list[str]:
    names: list[str] = []
    for r in runs:
        names.extend(p["name"] for p in r.meta["parameters"] if p["name"] not in names)
    return names


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "plot"


def _table(header, rows, first_left: bool = False) -> str:
    h = html.escape
    cls = lambda i: " class=\"l\"" if first_left and i == 0 else ""  # noqa: E731
    head = "".join(f"<th{cls(i)}>{h(c)}</th>" for i, c in enumerate(header))
    body = "".join("<tr>" + "".join(f"<td{cls(i)}>{h(c)}</td>" for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def write_report(paths, out: str | Path, png_dir: str | Path | None = None, command: str = "",
                 standing=None) -> Report:
    """Read the recordings, write the page (and the PNGs); returns the report. ``standing(run,
    report)``: the run's standing against its axis as (title, header, rows, note), or None."""
    from motor_twin.telemetry.axes_recording import axis_run_label, read_axes_all
    from motor_twin.telemetry.recording import read_recording

    runs = [run for path in paths for run in read_recording(path)]
    axes = {str(Path(path)): read_axes_all(path) for path in paths}
    labels = [axis_run_label(r, axes.get(r.source)) for r in runs]
    labels = [f"{Path(r.source).stem}:{label}" if len(paths) > 1 else label for r, label in zip(runs, labels)]
    report = Report(runs, labels, standing, axes)
    Path(out).write_text(report.html(command), encoding="utf-8")
    if png_dir is not None:
        report.write_pngs(Path(png_dir))
    return report


_HEAD = page_head("motor_twin report", """h1 { font-size: 22px; margin: 0 0 4px; } h2 { font-size: 17px; margin: 26px 0 8px; border-bottom: 1px solid #ddd; }
h3 { font-size: 14px; margin: 0 0 6px; }
p.meta, p.note { color: #666; font-size: 12px; } p.fault { color: #b00; font-weight: bold; }
tr.fault td { color: #b00; }
.cols { display: flex; flex-wrap: wrap; gap: 14px; }
.card { background: white; border: 1px solid #ddd; padding: 10px 12px; flex: 1 1 360px; max-width: 640px; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 2px 10px; font-size: 12.5px; margin: 0 0 8px; }
dt { color: #666; } dd { margin: 0; }""")
