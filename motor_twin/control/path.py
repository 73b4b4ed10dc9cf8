"""XY paths two axes follow together (an XY stage), and the contour error along them.

A path is a curve P(p) in the plane and a parameter p(t) that speeds up from rest to its
cruising rate W along a quintic smoothstep r(s) = 10 s^3 - 15 s^4 + 6 s^5 over ``ramp_s``,
cruises, and slows down the same way: p', p'', p''' stay continuous, so do the axes'
accelerations and jerks. Each axis's desired motion is one coordinate of P(p(t)), with its
derivatives by the chain rule:

    x'   = P1 p'
    x''  = P2 p'^2 + P1 p''
    x''' = P3 p'^3 + 3 P2 p' p'' + P1 p'''        (Pk: the k-th derivative of P in p)

A CSV path gives x(t), y(t) directly (p = t, no ramp: the file's own timing).

The contour error is the distance from the actual point to the path, not the per-axis errors:
for a circle the radial error, exact; for any other path the distance to the nearest segment
of the finely sampled path near the current parameter.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from motor_twin.config.safe_text import InputError, clip, quoted, read_utf8
from motor_twin.control.trajectory_error import TrajectoryError

SAMPLES_PER_PATH = 20000       # polyline of a path for its contour error: 15 um apart on a 0.3 m path
WINDOW_FRACTION = 0.05         # the nearest point is searched within +-5 % of the path's parameter span


class PathError(TrajectoryError):
    """A path that cannot be built (names the key or file line)."""


# ---- the parameter's timing: smooth start, cruise, smooth stop ---------------------------

def _smoothstep(s: float) -> tuple[float, float, float, float]:
    """(R, r, r', r'') of r(s) = 10 s^3 - 15 s^4 + 6 s^5 and its integral R from 0."""
    s2 = s * s
    return (s2 * s2 * (2.5 - 3.0 * s + s2), s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
            30.0 * s2 * (1.0 - 2.0 * s + s2), 60.0 * s * (1.0 - 3.0 * s + 2.0 * s2))


class SmoothPhase:
    """p(t) from 0 to ``span`` at cruising rate ``rate`` with ``ramp_s`` to start and to stop."""

    def __init__(self, span: float, rate: float, ramp_s: float):
        if span / rate < ramp_s:
            raise PathError(f"path.ramp_s: {ramp_s:g} s is longer than the path takes at its speed "
                            f"({span / rate:.4g} s); at most that")
        self.span, self.rate, self.ramp_s = span, rate, ramp_s
        self.duration_s = span / rate + ramp_s
        self._cruise_end_s = self.duration_s - ramp_s

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(p, p', p'', p''') at t."""
        w, T = self.rate, self.ramp_s
        if t <= 0.0:
            return 0.0, 0.0, 0.0, 0.0
        if t >= self.duration_s:
            return self.span, 0.0, 0.0, 0.0
        if t < T:
            big, r, r1, r2 = _smoothstep(t / T)
            return w * T * big, w * r, w * r1 / T, w * r2 / (T * T)
        if t <= self._cruise_end_s:
            return w * T / 2.0 + w * (t - T), w, 0.0, 0.0
        big, r, r1, r2 = _smoothstep((self.duration_s - t) / T)
        return self.span - w * T * big, w * r, -w * r1 / T, w * r2 / (T * T)

    def derivative_bounds(self, upto: int) -> list[float]:
        """sup over all t of |p^(i)(t)|, i = 1..``upto`` (index i - 1): p' <= W (r <= 1,
        then the cruise); p^(i) = W r^(i-1)(s) / T^(i-1) on the ramps (the stop's only flips
        signs), 0 while cruising, each r^(j) at the ends of [0, 1] or a real root of r^(j+1)."""
        r = np.polynomial.Polynomial([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])
        out = []
        for i in range(1, upto + 1):
            q = r.deriv(i - 1) if i > 1 else r
            pts = [0.0, 1.0] + [float(v.real) for v in q.deriv().roots()
                                if abs(v.imag) < 1e-9 and 0.0 < v.real < 1.0]
            out.append(self.rate * max(abs(float(q(u))) for u in pts) * (1.0 + 1e-9) / self.ramp_s ** (i - 1))
        return out

    def phases(self, t: np.ndarray) -> np.ndarray:
        return np.array([self.at(float(v))[0] for v in np.asarray(t, dtype=float)])


# ---- the curves --------------------------------------------------------------------------

class Circle:
    def __init__(self, center, radius, start_rad):
        self.cx, self.cy = center
        self.r, self.a0 = radius, start_rad

    def derivatives(self, p: float):
        a = self.a0 + p
        c, s, r = math.cos(a), math.sin(a), self.r
        return ((self.cx + r * c, self.cy + r * s), (-r * s, r * c), (-r * c, -r * s), (r * s, -r * c))

    def derivative_bound(self, axis: int, j: int) -> float:
        """sup over p of |d^j/dp^j| of coordinate ``axis``, j >= 1: R (a sine or cosine of
        the angle times R)."""
        return self.r

    def points(self, p: np.ndarray) -> np.ndarray:
        a = self.a0 + p
        return np.stack([self.cx + self.r * np.cos(a), self.cy + self.r * np.sin(a)], axis=-1)


class Line:
    def __init__(self, end):
        length = math.hypot(*end)
        self.ux, self.uy = end[0] / length, end[1] / length
        self.length = length

    def derivatives(self, p: float):
        return (self.ux * p, self.uy * p), (self.ux, self.uy), (0.0, 0.0), (0.0, 0.0)

    def derivative_bound(self, axis: int, j: int) -> float:
        """sup over p of |d^j/dp^j| of coordinate ``axis``, j >= 1: the direction's
        component, then 0 (p is the arc length)."""
        return abs((self.ux, self.uy)[axis]) if j == 1 else 0.0

    def points(self, p: np.ndarray) -> np.ndarray:
        return np.stack([self.ux * p, self.uy * p], axis=-1)


class FigureEight:
    """x = A sin p, y = (A/2) sin 2p: through the origin, where its speed is A sqrt(2) p'."""

    def __init__(self, size):
        self.a = size

    def derivatives(self, p: float):
        a, s1, c1, s2, c2 = self.a, math.sin(p), math.cos(p), math.sin(2 * p), math.cos(2 * p)
        return ((a * s1, 0.5 * a * s2), (a * c1, a * c2), (-a * s1, -2.0 * a * s2), (-a * c1, -4.0 * a * c2))

    def derivative_bound(self, axis: int, j: int) -> float:
        """sup over p of |d^j/dp^j| of coordinate ``axis``, j >= 1: A for A sin p, and
        (A / 2) 2^j for (A / 2) sin 2p."""
        return self.a if axis == 0 else 0.5 * self.a * 2.0 ** j

    def points(self, p: np.ndarray) -> np.ndarray:
        return np.stack([self.a * np.sin(p), 0.5 * self.a * np.sin(2 * p)], axis=-1)


class XYPathCurve:
    """A configured XY path (``config.XYPath``): the point and its derivatives at t, its
    duration, and the contour error of actual points."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.kind = cfg.kind
        if cfg.kind == "csv":
            self._splines = _csv_splines(cfg.file)
            self.duration_s = float(self._splines[0].x[-1])
            self.phase = None
            return
        if cfg.kind == "circle":
            self.curve = Circle(cfg.center_m, cfg.radius_m, math.radians(cfg.start_angle_deg))
            span, rate = 2.0 * math.pi * cfg.revolutions, cfg.speed_m_s / cfg.radius_m
        elif cfg.kind == "line":
            self.curve = Line(cfg.end_m)
            span, rate = self.curve.length, cfg.speed_m_s
        elif cfg.kind == "figure_eight":
            self.curve = FigureEight(cfg.size_m)
            span, rate = 2.0 * math.pi * cfg.revolutions, cfg.speed_m_s / (cfg.size_m * math.sqrt(2.0))
        else:
            raise PathError(f"path.kind: unknown {quoted(cfg.kind)}")
        self.phase = SmoothPhase(span, rate, cfg.ramp_s)
        self.duration_s = self.phase.duration_s

    def coordinate_at(self, t: float, axis: int) -> tuple[float, float, float, float]:
        """(x, x', x'', x''') of coordinate ``axis`` (0: x, 1: y) at t."""
        if self.phase is None:
            spline = self._splines[axis]
            tt = min(max(t, 0.0), self.duration_s)
            held = t >= self.duration_s or t <= 0.0
            x = float(spline(tt))
            if held:
                return x, 0.0, 0.0, 0.0
            return x, float(spline(tt, 1)), float(spline(tt, 2)), float(spline(tt, 3))
        p, p1, p2, p3 = self.phase.at(t)
        q0, q1, q2, q3 = (d[axis] for d in self.curve.derivatives(p))
        return q0, q1 * p1, q2 * p1 * p1 + q1 * p2, q3 * p1 ** 3 + 3.0 * q2 * p1 * p2 + q1 * p3

    def spline_pieces(self, axis: int):
        """A CSV path's coordinate ``axis`` as (breaks, coefficients): x(t) = c0 + c1 s + c2 s^2
        + c3 s^3 on [t_i, t_(i+1)], s = t - t_i, the cubic spline's own pieces."""
        spline = self._splines[axis]
        coeffs = [tuple(float(spline.c[3 - d, i]) for d in range(4)) for i in range(spline.c.shape[1])]
        return [float(v) for v in spline.x], coeffs

    def contour_error(self, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The distance of each actual point (x[i], y[i]) at t[i] to the path, m."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if self.kind == "circle":
            c = self.curve
            return np.abs(np.hypot(x - c.cx, y - c.cy) - c.r)
        poly, span = self._sampled()
        if self.phase is None:
            now = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        else:
            now = self.phase.phases(t)
        return nearest_distance(np.stack([x, y], axis=-1), poly, now / span * SAMPLES_PER_PATH,
                                max(20, int(WINDOW_FRACTION * SAMPLES_PER_PATH)))

    def contour_error_at(self, t: float, x: float, y: float) -> float:
        """The contour error of one point, as ``contour_error`` computes it: what a loop
        that has the cycle's positions computes once a cycle (the circle's radial error is a
        few float operations; the other kinds search the window of the sampled path)."""
        if self.kind == "circle":
            c = self.curve
            return abs(math.hypot(x - c.cx, y - c.cy) - c.r)
        return float(self.contour_error(np.array([t]), np.array([x]), np.array([y]))[0])

    def _sampled(self):
        """The path sampled at SAMPLES_PER_PATH + 1 points and the parameter's span, made
        once (a loop asks every cycle)."""
        if getattr(self, "_poly", None) is None:
            if self.phase is None:
                grid = np.linspace(0.0, self.duration_s, SAMPLES_PER_PATH + 1)
                self._poly = np.stack([self._splines[0](grid), self._splines[1](grid)], axis=-1)
                self._span = self.duration_s
            else:
                grid = np.linspace(0.0, self.phase.span, SAMPLES_PER_PATH + 1)
                self._poly = self.curve.points(grid)
                self._span = self.phase.span
        return self._poly, self._span


def nearest_distance(points: np.ndarray, poly: np.ndarray, index: np.ndarray, window: int) -> np.ndarray:
    """The distance of each point to the polyline ``poly``, over its segments within
    ``window`` of the point's own (fractional) ``index`` along it."""
    n_seg = len(poly) - 1
    out = np.empty(len(points))
    offsets = np.arange(-window, window + 1)
    a_all, d_all = poly[:-1], poly[1:] - poly[:-1]
    len2 = np.maximum(np.einsum("ij,ij->i", d_all, d_all), 1e-300)
    block = 2048                      # points at a time: (block x window) arrays stay small
    for start in range(0, len(points), block):
        pts = points[start:start + block]
        seg = np.clip(np.round(index[start:start + block]).astype(int)[:, None] + offsets[None, :], 0, n_seg - 1)
        a, d, l2 = a_all[seg], d_all[seg], len2[seg]
        rel = pts[:, None, :] - a
        s = np.clip(np.einsum("ijk,ijk->ij", rel, d) / l2, 0.0, 1.0)
        gap = rel - s[..., None] * d
        out[start:start + block] = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap).min(axis=1))
    return out


def _csv_splines(path: str):
    """Clamped cubic splines x(t), y(t) of a CSV file t_s,x_m,y_m (header optional), evenly
    spaced and starting at (0, 0), where the axes stand."""
    from scipy.interpolate import CubicSpline

    try:
        lines = read_utf8(path).splitlines()
    except OSError as exc:
        raise PathError(f"path.file: cannot read {clip(path)} ({exc.strerror})") from None
    except InputError as exc:
        raise PathError(f"{clip(path)}: {exc}") from None
    ts, xs, ys = [], [], []
    for lineno, row in enumerate(csv.reader(lines), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            t, x, y = float(row[0]), float(row[1]), float(row[2])
        except (ValueError, IndexError):
            if lineno == 1 and not ts:
                continue                         # header
            raise PathError(f"{clip(path)}:{lineno}: expected three numbers t_s,x_m,y_m, "
                            f"got {quoted(','.join(row[:4]))}") from None
        if not all(math.isfinite(v) for v in (t, x, y)):
            raise PathError(f"{clip(path)}:{lineno}: values must be finite numbers")
        if ts and t <= ts[-1]:
            raise PathError(f"{clip(path)}:{lineno}: time {t:g} s does not increase (previous {ts[-1]:g} s)")
        ts.append(t)
        xs.append(x)
        ys.append(y)
    if len(ts) < 4:
        raise PathError(f"{clip(path)}: need at least 4 samples, got {len(ts)}")
    if abs(xs[0]) > 1e-9 or abs(ys[0]) > 1e-9:
        raise PathError(f"{clip(path)}: the path starts at ({xs[0]:g}, {ys[0]:g}) m; it must start at (0, 0), "
                        f"where the axes stand at rest")
    steps = sorted(b - a for a, b in zip(ts, ts[1:]))
    median = steps[len(steps) // 2]
    for i in range(1, len(ts)):
        if ts[i] - ts[i - 1] > 1.5 * median:
            raise PathError(f"{clip(path)}: gap of {ts[i] - ts[i - 1]:g} s before t = {ts[i]:g} s; "
                            f"samples must be evenly spaced ({median:g} s)")
    t0 = ts[0]
    rel = [v - t0 for v in ts]
    return (CubicSpline(rel, xs, bc_type="clamped"), CubicSpline(rel, ys, bc_type="clamped"))


class PathCoordinate:
    """One coordinate of an XY path as a trajectory the controllers take (``at(t)``)."""

    def __init__(self, curve: XYPathCurve, axis: int):
        self.curve, self.axis = curve, axis
        self.duration_s = curve.duration_s
        # one cycle, the path; its last quarter stands for "the last motion cycle"
        self.cycle_starts_s = [0.0, 0.75 * curve.duration_s]
        self.last_cycle_start_s = self.cycle_starts_s[-1]

    def last_cycle_start(self, duration_s: float) -> float:
        return self.last_cycle_start_s if duration_s >= self.duration_s - 1e-9 else 0.0

    def at(self, t: float) -> tuple[float, float, float, float]:
        return self.curve.coordinate_at(t, self.axis)
