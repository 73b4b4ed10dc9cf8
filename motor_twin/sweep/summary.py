"""What a sweep's table says: per controller the median, 95th percentile and worst case
(with the settings that produced it), who wins where, and where DIARC does not win; the
theory columns (Theorem 1, excitation) summarised; and a self-contained HTML report.
"""

from __future__ import annotations

import html
import math

import numpy as np

from motor_twin.telemetry.tables import within_columns


def _frame(table):
    """Columns as numpy / lists, without pandas."""
    return {name: table.column(name).to_pylist() for name in table.column_names}


def _settings(cols, i, keys) -> str:
    parts = []
    for k in keys:
        if k == "controller.kind":
            continue
        v = cols[k][i]
        parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    return ", ".join(parts) or "(the base session)"


def summarize(table, keys, metric: str = "e_rms_m") -> dict:
    cols = _frame(table)
    n = table.num_rows
    ok = [i for i in range(n) if cols["error"][i] is None and cols[metric][i] is not None
          and math.isfinite(cols[metric][i])]
    kinds = sorted({cols["controller"][i] for i in ok}, key=lambda k: ("diarc", "iarc", "darc", "pid").index(k)
                   if k in ("diarc", "iarc", "darc", "pid") else 9)
    per = {}
    for k in kinds:
        idx = [i for i in ok if cols["controller"][i] == k]
        vals = np.array([cols[metric][i] for i in idx])
        ef = np.array([cols["e_final_max_m"][i] for i in idx])
        worst = idx[int(np.argmax(vals))]
        wb = [cols["t1_within_bound"][i] for i in idx if cols["t1_within_bound"][i] is not None]
        per[k] = {"runs": len(idx), "median": float(np.median(vals)), "p95": float(np.percentile(vals, 95)),
                  "worst": float(vals.max()), "worst_settings": _settings(cols, worst, keys),
                  "worst_run": cols["run"][worst],
                  "e_F_median": float(np.median(ef)), "e_F_p95": float(np.percentile(ef, 95)),
                  "e_F_worst": float(ef.max()),
                  "within_bound": (sum(bool(w) for w in wb), len(wb)),
                  "persistently_exciting": _count_true([cols["pe_persistently_exciting"][i] for i in idx]),
                  "pe_cycle_cond_median": _nanmedian([cols["pe_cycle_cond"][i] for i in idx]),
                  "pe_move_cond_median": _nanmedian([cols["pe_move_cond"][i] for i in idx]),
                  "pe_cycle_lambda_min": _nanmin([cols["pe_cycle_lambda_min"][i] for i in idx])}
    # who wins each scenario: runs that share every setting except the controller
    groups: dict = {}
    others = [k for k in keys if k != "controller.kind"]
    for i in ok:
        key = (cols["sample"][i],) + tuple(str(cols[k][i]) for k in others)
        groups.setdefault(key, []).append(i)
    wins = {k: 0 for k in kinds}
    losses = []                                  # scenarios where DIARC does not win
    contested = 0
    for key, idx in groups.items():
        if len({cols["controller"][i] for i in idx}) < 2:
            continue
        contested += 1
        best = min(idx, key=lambda i: cols[metric][i])
        wins[cols["controller"][best]] += 1
        d = [i for i in idx if cols["controller"][i] == "diarc"]
        if d and cols["controller"][best] != "diarc":
            losses.append({"settings": _settings(cols, d[0], keys), "winner": cols["controller"][best],
                           "diarc": cols[metric][d[0]], "best": cols[metric][best],
                           "ratio": cols[metric][d[0]] / cols[metric][best]})
    losses.sort(key=lambda r: -r["ratio"])
    return {"metric": metric, "runs": n, "errors": n - len(ok), "per": per, "wins": wins,
            "scenarios": contested, "diarc_losses": losses}


def _count_true(v):
    """(how many true, of how many known): the runs with a verdict."""
    known = [bool(x) for x in v if x is not None]
    return sum(known), len(known)


def _nanmedian(v):
    a = np.array([x for x in v if x is not None and math.isfinite(x)])
    return float(np.median(a)) if len(a) else math.nan


def _nanmin(v):
    a = np.array([x for x in v if x is not None and math.isfinite(x)])
    return float(a.min()) if len(a) else math.nan


def format_summary(s: dict, losses_shown: int = 5) -> str:
    m = s["metric"]
    unit = 1e6 if m.endswith("_m") else 1.0
    u = " um" if m.endswith("_m") else ""
    lines = [f"{s['runs']} runs" + (f", {s['errors']} refused (see the error column)" if s["errors"] else ""),
             f"{'controller':<10} {'runs':>6} {'median':>9} {'p95':>9} {'worst':>9}  "
             f"{'e_F median/p95/worst':<22} {'bound':>7} {'cond':>9} {'PE':>7}"]
    for k, p in s["per"].items():
        wb = p["within_bound"]
        wbt = f"{wb[0]}/{wb[1]}" if wb[1] else "-"
        e_f = f"{p['e_F_median'] * 1e6:.2f}/{p['e_F_p95'] * 1e6:.2f}/{p['e_F_worst'] * 1e6:.2f}"
        cond = f"{p['pe_cycle_cond_median']:.0f}/{p['pe_move_cond_median']:.0f}"
        pe = p["persistently_exciting"]
        pet = f"{pe[0]}/{pe[1]}" if pe[1] else "-"
        lines.append(f"{k:<10} {p['runs']:>6} {p['median'] * unit:9.3f} {p['p95'] * unit:9.3f} {p['worst'] * unit:9.3f}"
                     f"  {e_f:<22} {wbt:>7} {cond:>9} {pet:>7}")
    lines.append(f"(median, p95, worst: {m}{u}; e_F in um; bound: runs within Theorem 1's bound;")
    lines.append(" cond: median condition number of the excitation (47), per cycle / per move;")
    lines.append(" PE: runs persistently exciting, (47) over every window of pe_window_s)")
    for k, p in s["per"].items():
        lines += within_columns(f"worst {k}: {m} {p['worst'] * unit:.3f}{u} at {p['worst_settings']} "
                             f"(run {p['worst_run']})")
    if s["scenarios"]:
        w = ", ".join(f"{k} {v}" for k, v in s["wins"].items())
        lines.append(f"best {m} per scenario ({s['scenarios']} scenarios): {w}")
        lost = s["diarc_losses"]
        if "diarc" in s["per"]:
            lines.append(f"DIARC does not win in {len(lost)} of {s['scenarios']} scenarios"
                         + (":" if lost else ""))
            for r in lost[:losses_shown]:
                lines += within_columns(f"  {r['winner']} {r['best'] * unit:.3f} vs DIARC {r['diarc'] * unit:.3f}{u} "
                                     f"(x{r['ratio']:.2f}) at {r['settings']}", indent="      ")
            if len(lost) > losses_shown:
                lines.append(f"  ... {len(lost) - losses_shown} more in the table")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- HTML

def _color(x: float) -> str:
    """0 -> green, 1 -> red (a plain two-colour scale, no external assets)."""
    x = min(1.0, max(0.0, x))
    r, g = int(40 + 200 * x), int(170 - 120 * x)
    return f"rgb({r},{g},70)"


def _heatmap_svg(cols, rows_idx, ax, ay, metric, bins=8) -> str:
    xs = np.array([cols[ax][i] for i in rows_idx], dtype=float)
    ys = np.array([cols[ay][i] for i in rows_idx], dtype=float)
    vs = np.array([cols[metric][i] for i in rows_idx], dtype=float)
    if not len(vs):
        return "<p>no runs</p>"

    def edges(a):
        u = np.unique(a)
        if len(u) <= bins:                       # a grid axis: one cell per value
            mids = (u[1:] + u[:-1]) / 2 if len(u) > 1 else np.array([])
            return np.concatenate([[u[0] - 0.5], mids, [u[-1] + 0.5]]) if len(u) > 1 else np.array([u[0] - 0.5, u[0] + 0.5]), u
        e = np.linspace(a.min(), a.max(), bins + 1)
        return e, (e[1:] + e[:-1]) / 2

    ex, cx = edges(xs)
    ey, cy = edges(ys)
    ix = np.clip(np.searchsorted(ex, xs, side="right") - 1, 0, len(cx) - 1)
    iy = np.clip(np.searchsorted(ey, ys, side="right") - 1, 0, len(cy) - 1)
    grid = np.full((len(cy), len(cx)), np.nan)
    for j in range(len(cy)):
        for i in range(len(cx)):
            sel = (ix == i) & (iy == j)
            if sel.any():
                grid[j, i] = np.median(vs[sel])
    lo, hi = np.nanmin(grid), np.nanmax(grid)
    cw, ch, left, top = 56, 30, 90, 10
    w, h = left + cw * len(cx) + 10, top + ch * len(cy) + 50
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-size="10" font-family="sans-serif">']
    for j in range(len(cy)):
        for i in range(len(cx)):
            v = grid[j, i]
            x, y = left + i * cw, top + (len(cy) - 1 - j) * ch
            if math.isnan(v):
                out.append(f'<rect x="{x}" y="{y}" width="{cw}" height="{ch}" fill="#eee"/>')
                continue
            frac = (v - lo) / (hi - lo) if hi > lo else 0.0
            out.append(f'<rect x="{x}" y="{y}" width="{cw}" height="{ch}" fill="{_color(frac)}">'
                       f'<title>{html.escape(ax)}={cx[i]:.4g}, {html.escape(ay)}={cy[j]:.4g}: {v * 1e6:.3f} um</title></rect>')
            out.append(f'<text x="{x + cw / 2}" y="{y + ch / 2 + 3}" text-anchor="middle" fill="white">{v * 1e6:.2f}</text>')
    for i, c in enumerate(cx):
        out.append(f'<text x="{left + i * cw + cw / 2}" y="{top + ch * len(cy) + 14}" text-anchor="middle">{c:.3g}</text>')
    for j, c in enumerate(cy):
        out.append(f'<text x="{left - 4}" y="{top + (len(cy) - 1 - j) * ch + ch / 2 + 3}" text-anchor="end">{c:.3g}</text>')
    out.append(f'<text x="{left + cw * len(cx) / 2}" y="{top + ch * len(cy) + 32}" text-anchor="middle">{html.escape(ax)}</text>')
    out.append(f'<text x="12" y="{top + ch * len(cy) / 2}" transform="rotate(-90 12 {top + ch * len(cy) / 2})" '
               f'text-anchor="middle">{html.escape(ay)}</text></svg>')
    return "".join(out)


def html_report(table, sweep, summary: dict) -> str:
    """One self-contained page: no scripts, styles or fonts fetched from anywhere."""
    cols = _frame(table)
    esc = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>motor-twin sweep</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:72em}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f4f4f4}"
             "td.l{text-align:left}pre{background:#f8f8f8;padding:1em}</style></head><body>",
             f"<h1>Sweep {esc(sweep.path)}</h1>",
             f"<p>base {esc(sweep.base or '(default session)')}, {esc(' '.join(sweep.overrides) or 'no --set')}; "
             f"{summary['runs']} runs; seed {sweep.seed}; axes: {esc(', '.join(sweep.keys))}</p>",
             "<h2>Summary</h2><pre>", esc(format_summary(summary, 20)), "</pre>"]
    if sweep.heatmap:
        ax, ay = sweep.heatmap
        parts.append(f"<h2>Median {esc(summary['metric'])} (um) over {esc(ax)} and {esc(ay)}</h2>")
        ok = [i for i in range(table.num_rows) if cols["error"][i] is None and cols[summary["metric"]][i] is not None]
        for k in summary["per"]:
            idx = [i for i in ok if cols["controller"][i] == k]
            try:
                svg = _heatmap_svg(cols, idx, ax, ay, summary["metric"])
            except (TypeError, ValueError):
                svg = "<p>(these axes are not numeric)</p>"
            parts.append(f"<h3>{esc(k)}</h3>{svg}")
    parts.append("<h2>Worst cases</h2><table><tr><th>controller</th><th>run</th>"
                 f"<th>{esc(summary['metric'])} um</th><th>e_F um</th><th>within bound</th>"
                 "<th>cycle cond</th><th>move cond</th><th class='l'>settings</th></tr>")
    m = summary["metric"]
    ok = [i for i in range(table.num_rows) if cols["error"][i] is None and cols[m][i] is not None]
    for k in summary["per"]:
        idx = sorted([i for i in ok if cols["controller"][i] == k], key=lambda i: -cols[m][i])[:5]
        for i in idx:
            parts.append(f"<tr><td class='l'>{esc(k)}</td><td>{cols['run'][i]}</td><td>{cols[m][i] * 1e6:.3f}</td>"
                         f"<td>{cols['e_final_max_m'][i] * 1e6:.2f}</td><td>{cols['t1_within_bound'][i]}</td>"
                         f"<td>{_fmt(cols['pe_cycle_cond'][i])}</td><td>{_fmt(cols['pe_move_cond'][i])}</td>"
                         f"<td class='l'>{esc(_settings(cols, i, sweep.keys))}</td></tr>")
    parts.append("</table>")
    lost = summary["diarc_losses"]
    if lost:
        parts.append(f"<h2>Where DIARC does not win ({len(lost)} of {summary['scenarios']} scenarios)</h2>"
                     "<table><tr><th>winner</th><th>its value um</th><th>DIARC um</th><th>ratio</th>"
                     "<th class='l'>settings</th></tr>")
        for r in lost[:50]:
            parts.append(f"<tr><td class='l'>{esc(r['winner'])}</td><td>{r['best'] * 1e6:.3f}</td>"
                         f"<td>{r['diarc'] * 1e6:.3f}</td><td>{r['ratio']:.2f}</td>"
                         f"<td class='l'>{esc(r['settings'])}</td></tr>")
        parts.append("</table>")
    parts.append("</body></html>")
    return "".join(parts)


def _fmt(v):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.0f}"
