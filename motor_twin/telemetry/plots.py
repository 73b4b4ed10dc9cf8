"""Small time-series plots for the HTML report: one figure model, drawn as inline SVG (for
the page) or as PNG (``motor-twin report --png DIR``, drawn with Pillow).

Written here rather than taken from a plotting library: the report needs only line plots
over time with a band, a few marks and axes with units, matplotlib is not a dependency
(it is large, and compiled), and SVG text needs no library at all. Long series are reduced
to each pixel column's minimum and maximum (in time order), so a one-sample peak, e_M,
stays on the picture as it does in the viewer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np

INK = (40, 40, 40)
GRID = (225, 225, 225)
AXIS = (120, 120, 120)


@dataclass
class Series:
    x: np.ndarray
    y: np.ndarray
    color: tuple[int, int, int]
    label: str = ""
    width: float = 1.4
    kind: str = "line"          # line | step (piecewise constant) | path (x not time: drawn as given) | cross | circle
    dashed: bool = False        # (SVG only; the PNG draws it solid)
    size: float = 4.0           # a marker's half-width in px (cross, circle)


@dataclass
class Figure:
    title: str
    y_label: str
    x_label: str = "t [s]"
    series: list[Series] = field(default_factory=list)
    width: int = 560
    height: int = 250
    y_range: tuple[float, float] | None = None
    note: str = ""               # one line under the plot (what is not drawn, e.g. "no data")
    equal_scale: bool = False    # one unit the same length on both axes (an XY path: a circle stays round)

    def add(self, *args, **kw) -> "Figure":
        self.series.append(Series(*args, **kw))
        return self

    @property
    def empty(self) -> bool:
        return not any(len(s.x) for s in self.series)


# ---------------------------------------------------------------------------- layout

MARGIN = {"left": 62, "right": 14, "top": 34, "bottom": 38}
KEY_H = 16


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Ticks at 1, 2 or 5 x 10^k covering [lo, hi] with about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / target
    k = math.floor(math.log10(raw))
    step = next(m * 10.0 ** k for m in (1, 2, 5, 10) if m * 10.0 ** k >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    n = int(math.floor((hi - first) / step + 1e-9)) + 1
    return [round(first + i * step, 12) + 0.0 for i in range(n)]


def tick_text(v: float, ticks: list[float]) -> str:
    step = ticks[1] - ticks[0] if len(ticks) > 1 else abs(v) or 1.0
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    if abs(v) >= 1e5 or (v != 0 and abs(v) < 1e-3):
        return f"{v:.3g}"
    return f"{v:.{decimals}f}" if decimals else f"{v:.0f}"


def decimate(x: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ~2 points per pixel column: each column's min and max, in time order."""
    n = len(x)
    if n <= 2 * columns:
        return x, y
    size = int(math.ceil(n / columns))
    m = n // size * size
    xs, ys = x[:m].reshape(-1, size), y[:m].reshape(-1, size)
    i_min, i_max = np.argmin(ys, axis=1), np.argmax(ys, axis=1)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    rows = np.arange(len(xs))
    out_x = np.stack([xs[rows, first], xs[rows, second]], axis=1).ravel()
    out_y = np.stack([ys[rows, first], ys[rows, second]], axis=1).ravel()
    if m < n:
        out_x, out_y = np.append(out_x, x[m:]), np.append(out_y, y[m:])
    return out_x, out_y


@dataclass
class _Frame:
    x0: float
    x1: float
    y0: float
    y1: float
    left: float
    top: float
    w: float
    h: float
    xticks: list[float]
    yticks: list[float]

    def px(self, x):
        return self.left + (np.asarray(x, dtype=float) - self.x0) / (self.x1 - self.x0) * self.w

    def py(self, y):
        return self.top + (self.y1 - np.asarray(y, dtype=float)) / (self.y1 - self.y0) * self.h


def _frame(fig: Figure) -> _Frame:
    keyed = any(s.label for s in fig.series)
    top = MARGIN["top"] + (KEY_H if keyed else 0)
    w = fig.width - MARGIN["left"] - MARGIN["right"]
    h = fig.height - top - MARGIN["bottom"]
    xs = [s.x for s in fig.series if len(s.x)]
    ys = [s.y[np.isfinite(s.y)] for s in fig.series if len(s.y)]
    ys = [y for y in ys if len(y)]
    x0, x1 = (min(float(x.min()) for x in xs), max(float(x.max()) for x in xs)) if xs else (0.0, 1.0)
    if x1 <= x0:
        x1 = x0 + 1.0
    if fig.y_range is not None:
        y0, y1 = fig.y_range
    elif ys:
        y0, y1 = min(float(y.min()) for y in ys), max(float(y.max()) for y in ys)
        pad = (y1 - y0) * 0.06 if y1 > y0 else max(abs(y0) * 0.1, 1.0)
        y0, y1 = y0 - pad, y1 + pad
    else:
        y0, y1 = -1.0, 1.0
    if fig.equal_scale:
        x0, x1 = x0 - (x1 - x0) * 0.04, x1 + (x1 - x0) * 0.04
        per_px = max((x1 - x0) / w, (y1 - y0) / h)       # the larger of the two, for both
        xc, yc = (x0 + x1) / 2, (y0 + y1) / 2
        x0, x1 = xc - per_px * w / 2, xc + per_px * w / 2
        y0, y1 = yc - per_px * h / 2, yc + per_px * h / 2
    return _Frame(x0, x1, y0, y1, MARGIN["left"], top, w, h, nice_ticks(x0, x1, 8), nice_ticks(y0, y1, 5))


def _rgb(c) -> str:
    return f"rgb({c[0]},{c[1]},{c[2]})"


# ---------------------------------------------------------------------------- SVG

def to_svg(fig: Figure, ident: str) -> str:
    """The figure as an inline ``<svg>`` element (``ident``: unique in the page, for its clip)."""
    f = _frame(fig)
    W, H = fig.width, fig.height
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W} {H}" width="{W}" height="{H}" '
           f'role="img" aria-label="{escape(fig.title, {chr(34): "&quot;"})}" class="plot">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<text x="{f.left}" y="18" class="title">{escape(fig.title)}</text>',
           f'<clipPath id="c{ident}"><rect x="{f.left}" y="{f.top}" width="{f.w}" height="{f.h}"/></clipPath>']
    for t in f.yticks:
        y = float(f.py(t))
        out.append(f'<line x1="{f.left}" x2="{f.left + f.w}" y1="{y:.1f}" y2="{y:.1f}" stroke="{_rgb(GRID)}"/>')
        out.append(f'<text x="{f.left - 6}" y="{y + 4:.1f}" text-anchor="end" class="tick">'
                   f'{tick_text(t, f.yticks)}</text>')
    for t in f.xticks:
        x = float(f.px(t))
        out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{f.top}" y2="{f.top + f.h}" stroke="{_rgb(GRID)}"/>')
        out.append(f'<text x="{x:.1f}" y="{f.top + f.h + 15}" text-anchor="middle" class="tick">'
                   f'{tick_text(t, f.xticks)}</text>')
    out.append(f'<rect x="{f.left}" y="{f.top}" width="{f.w}" height="{f.h}" fill="none" stroke="{_rgb(AXIS)}"/>')
    out.append(f'<text x="{f.left + f.w / 2:.1f}" y="{H - 6}" text-anchor="middle" class="axis">'
               f'{escape(fig.x_label)}</text>')
    out.append(f'<text transform="translate(14 {f.top + f.h / 2:.1f}) rotate(-90)" text-anchor="middle" '
               f'class="axis">{escape(fig.y_label)}</text>')
    out.append(f'<g clip-path="url(#c{ident})">')
    for s in fig.series:
        if not len(s.x):
            continue
        color = _rgb(s.color)
        if s.kind in ("cross", "circle"):
            for x, y in zip(f.px(s.x), f.py(s.y)):
                if s.kind == "circle":
                    out.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{s.size:g}" fill="none" stroke="{color}" '
                               f'stroke-width="1.8"/>')
                else:
                    r = s.size
                    out.append(f'<path d="M{x - r:.1f} {y - r:.1f}l{2 * r:g} {2 * r:g}m0 {-2 * r:g}l{-2 * r:g} {2 * r:g}" '
                               f'stroke="{color}" stroke-width="2"/>')
            continue
        x, y = s.x, s.y
        if s.kind == "step" and len(x) > 1:
            x = np.repeat(x, 2)[1:]
            y = np.repeat(y, 2)[:-1]
        if s.kind != "path":
            x, y = decimate(np.asarray(x, float), np.asarray(y, float), int(f.w))
        x, y = np.asarray(x, float), np.asarray(y, float)
        ok = np.isfinite(y)
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(f.px(x[ok]), f.py(y[ok])))
        dash = ' stroke-dasharray="6 4"' if s.dashed else ""
        out.append(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="{s.width:g}" '
                   f'stroke-linejoin="round"{dash}/>')
    out.append("</g>")
    x = f.left
    for s in fig.series:
        if s.label:
            out.append(f'<rect x="{x}" y="{MARGIN["top"] - 8}" width="14" height="4" fill="{_rgb(s.color)}"/>')
            out.append(f'<text x="{x + 18}" y="{MARGIN["top"] - 2}" class="key">{escape(s.label)}</text>')
            x += 30 + 6.6 * len(s.label)
    if fig.note:
        out.append(f'<text x="{f.left + f.w / 2:.1f}" y="{f.top + f.h / 2:.1f}" text-anchor="middle" '
                   f'class="note">{escape(fig.note)}</text>')
    out.append("</svg>")
    return "\n".join(out)


SVG_STYLE = """svg.plot text { font-family: DejaVu Sans, Arial, sans-serif; fill: rgb(40,40,40); }
svg.plot .title { font-size: 13px; font-weight: bold; }
svg.plot .tick { font-size: 10.5px; }
svg.plot .axis { font-size: 11.5px; }
svg.plot .key { font-size: 10.5px; }
svg.plot .note { font-size: 12px; fill: rgb(120,120,120); }"""

# what every self-contained page of plots shares (the run report, the health page)
_PAGE_CSS = """body { font-family: DejaVu Sans, Arial, sans-serif; color: #222; margin: 24px 32px; background: #fafafa; }
table { border-collapse: collapse; font-size: 12.5px; background: white; }
th, td { border: 1px solid #ddd; padding: 3px 8px; text-align: right; white-space: nowrap; }
th.l, td.l { text-align: left; white-space: normal; }
.plots { display: flex; flex-wrap: wrap; gap: 10px; }
figure { margin: 0; border: 1px solid #ddd; background: white; }"""


def page_head(title: str, css: str) -> str:
    """The head of a self-contained HTML page of plots: nothing fetched, the plots' style
    and the page's own ``css`` after the shared rules."""
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{title}</title>\n<style>\n{_PAGE_CSS}\n{css}\n{SVG_STYLE}\n</style></head><body>")


# ---------------------------------------------------------------------------- PNG

def to_png(fig: Figure, path, scale: int = 2) -> None:
    """The same figure as a PNG, ``scale`` x its size (drawn with Pillow)."""
    from PIL import Image, ImageDraw, ImageFont

    f = _frame(fig)
    S = scale
    img = Image.new("RGB", (fig.width * S, fig.height * S), "white")
    d = ImageDraw.Draw(img)

    def font(size):
        return ImageFont.load_default(size=size * S)

    tick, title, axis = font(10.5), font(13), font(11.5)
    left, top, right, bottom = f.left * S, f.top * S, (f.left + f.w) * S, (f.top + f.h) * S
    for t in f.yticks:
        y = float(f.py(t)) * S
        d.line([(left, y), (right, y)], fill=GRID, width=S)
        text = tick_text(t, f.yticks)
        w = d.textlength(text, font=tick)
        d.text((left - 6 * S - w, y - 7 * S), text, fill=INK, font=tick)
    for t in f.xticks:
        x = float(f.px(t)) * S
        d.line([(x, top), (x, bottom)], fill=GRID, width=S)
        text = tick_text(t, f.xticks)
        d.text((x - d.textlength(text, font=tick) / 2, bottom + 4 * S), text, fill=INK, font=tick)
    d.text((left, 5 * S), fig.title, fill=INK, font=title)
    xl = d.textlength(fig.x_label, font=axis)
    d.text(((left + right) / 2 - xl / 2, (fig.height - 18) * S), fig.x_label, fill=INK, font=axis)
    label = Image.new("RGBA", (int(d.textlength(fig.y_label, font=axis)) + 4, 16 * S), (255, 255, 255, 0))
    ImageDraw.Draw(label).text((2, 0), fig.y_label, fill=INK, font=axis)
    label = label.rotate(90, expand=True)
    img.paste(label, (3 * S, int((top + bottom) / 2 - label.height / 2)), label)
    plot = Image.new("RGB", (int(f.w * S), int(f.h * S)), "white")
    pd = ImageDraw.Draw(plot)
    for yv in f.yticks:
        y = float(f.py(yv)) * S - top
        pd.line([(0, y), (plot.width, y)], fill=GRID, width=S)
    for xv in f.xticks:
        x = float(f.px(xv)) * S - left
        pd.line([(x, 0), (x, plot.height)], fill=GRID, width=S)
    for s in fig.series:
        if not len(s.x):
            continue
        if s.kind in ("cross", "circle"):
            for x, y in zip(f.px(s.x) * S - left, f.py(s.y) * S - top):
                r = s.size * S
                if s.kind == "circle":
                    pd.ellipse([x - r, y - r, x + r, y + r], outline=s.color, width=2 * S)
                else:
                    pd.line([(x - r, y - r), (x + r, y + r)], fill=s.color, width=2 * S)
                    pd.line([(x - r, y + r), (x + r, y - r)], fill=s.color, width=2 * S)
            continue
        x, y = np.asarray(s.x, float), np.asarray(s.y, float)
        if s.kind == "step" and len(x) > 1:
            x, y = np.repeat(x, 2)[1:], np.repeat(y, 2)[:-1]
        if s.kind != "path":
            x, y = decimate(x, y, int(f.w))
        ok = np.isfinite(y)
        pts = list(zip((f.px(x[ok]) * S - left).tolist(), (f.py(y[ok]) * S - top).tolist()))
        if len(pts) > 1:
            pd.line(pts, fill=s.color, width=max(1, round(s.width * S)), joint="curve")
    img.paste(plot, (int(left), int(top)))
    d.rectangle([left, top, right, bottom], outline=AXIS, width=S)
    x = left
    key = font(10.5)
    for s in fig.series:
        if s.label:
            d.rectangle([x, (MARGIN["top"] - 8) * S, x + 14 * S, (MARGIN["top"] - 4) * S], fill=s.color)
            d.text((x + 18 * S, (MARGIN["top"] - 12) * S), s.label, fill=INK, font=key)
            x += 26 * S + d.textlength(s.label, font=key)
    if fig.note:
        w = d.textlength(fig.note, font=tick)
        d.text(((left + right) / 2 - w / 2, (top + bottom) / 2), fig.note, fill=AXIS, font=tick)
    img.save(path)
