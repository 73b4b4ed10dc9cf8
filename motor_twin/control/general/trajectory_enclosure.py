"""An enclosure of the desired trajectory and its derivatives over time segments, for the
a priori bound over Omega (control/general/apriori.py).

Every instant t in [0, end] lies in some segment [t_lo, t_hi], and every derivative
x_1d^(k)(t), k = 0..order, as ``trajectory.at`` computes it, lies in that segment's
[lo_k, hi_k]. How the range over a segment is found depends on what is known of the
trajectory:

* piecewise cubic (the point-to-point move, a CSV profile): the segments never straddle a
  break (the jerk, and so x_1d''', jumps there), and on each piece the polynomial's range
  is exact: its values at the segment's ends and at the roots of its derivative inside;
* a sum of sines faded in by a smoothstep: sampled every ``sample_s``, the range of a
  derivative between two samples a and b is within [min(f(a), f(b)) - L (b - a) / 2,
  max(f(a), f(b)) + L (b - a) / 2] for L >= sup |f'| (f cannot climb faster than L from
  either end), with L the next derivative's bound over the whole trajectory (Leibniz's rule
  over the fade-in, the smoothstep's derivatives at their exact extrema);
* one coordinate of an XY path along a circle, a line or a figure eight (control/path.py):
  sampled and widened the same way, L from Faa di Bruno's formula over the curve's and the
  phase's derivative bounds (control/general/path_slopes.py);
* one coordinate of a CSV path: its cubic spline's pieces, exact as the piecewise cubic's,
  and at t = 0, where the path is at rest, x(0) with every derivative 0;
* any other trajectory: sampled, each segment widened by its largest step between
  neighbouring samples. That covers smooth motion, but it is not proven, and ``proven``
  says so.

After its end a trajectory is held (``trajectory_eval.piecewise_at``, the path's phase): x
at its end value, every derivative 0; for the piecewise kinds the last segment covers
[duration, end], the sampled kinds are sampled up to end.

Each range is widened by a few ulps of the largest term that enters it, so that the
rounding of the evaluation in ``at`` stays inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import comb

import numpy as np

from motor_twin.control.general.path_slopes import path_slopes
from motor_twin.control.path import PathCoordinate
from motor_twin.control.trajectory import PiecewiseCubic, Sinusoid

SEGMENT_SAMPLES = 5      # samples per time segment (the length of a segment: 5 sample_s)
ROUNDING = 64 * 2.0 ** -52   # relative widening that covers the evaluation's rounding


@dataclass
class TrajectoryEnclosure:
    """``lo``, ``hi``: (segments, order + 1), the range of x_1d^(k) over each segment;
    ``t_lo``, ``t_hi``: the segments' times; ``stroke_m``: the range of x_1d over the motion;
    ``proven``: whether every instant's values are inside by construction (see the module)."""
    lo: np.ndarray
    hi: np.ndarray
    t_lo: np.ndarray
    t_hi: np.ndarray
    stroke_m: float
    proven: bool


def trajectory_enclosure(trajectory, order: int, sample_s: float, end_s: float | None = None) -> TrajectoryEnclosure:
    """The enclosure of x_1d, ..., x_1d^(order) (order <= 3) over [0, ``end_s``] (default:
    the trajectory's duration), in segments of about SEGMENT_SAMPLES * ``sample_s``."""
    end = trajectory.duration_s if end_s is None else max(float(end_s), trajectory.duration_s)
    path = trajectory if isinstance(trajectory, PathCoordinate) else None
    if isinstance(trajectory, Sinusoid):
        return _widened_samples(trajectory, order, sample_s, end, _sinusoid_slopes(trajectory, order))
    if path is not None and path.curve.phase is not None:
        return _widened_samples(trajectory, order, sample_s, end, path_slopes(path.curve, path.axis, order))
    if isinstance(trajectory, PiecewiseCubic):
        out = _piecewise(trajectory.breaks, trajectory.coeffs, order, SEGMENT_SAMPLES * sample_s)
        if end > trajectory.duration_s:
            _append_rest(out, trajectory.duration_s, end, trajectory.end_position_m, order)  # held
        return out
    if path is not None:
        breaks, coeffs = path.curve.spline_pieces(path.axis)
        out = _piecewise(breaks, coeffs, order, SEGMENT_SAMPLES * sample_s)
        # a CSV path is at rest at t = 0 and from its end on: every derivative 0 there
        _append_rest(out, 0.0, 0.0, path.at(0.0)[0], order)
        _append_rest(out, path.duration_s, end, path.at(path.duration_s)[0], order)
        return out
    return _sampled(trajectory, order, sample_s, end)


def _append_rest(out: TrajectoryEnclosure, t_lo: float, t_hi: float, x: float, order: int) -> None:
    """A segment [t_lo, t_hi] where the trajectory stands at x, every derivative 0."""
    row = np.zeros(order + 1)
    row[0] = x
    pad = ROUNDING * abs(x)
    out.lo = np.vstack([out.lo, row - pad])
    out.hi = np.vstack([out.hi, row + pad])
    out.t_lo = np.append(out.t_lo, t_lo)
    out.t_hi = np.append(out.t_hi, t_hi)


def _cubic_range(c, a: float, b: float, order: int):
    """(lo, hi) per derivative 0..order of c0 + c1 s + c2 s^2 + c3 s^3 over s in [a, b]:
    at the ends and where the next derivative vanishes inside (its real roots, in closed
    form: the derivative is at most quadratic; a sweep encloses thousands of pieces)."""
    lo, hi = np.empty(order + 1), np.empty(order + 1)
    p = [float(v) for v in c]
    far = max(abs(a), abs(b))
    for k in range(order + 1):
        if k:
            p = [i * p[i] for i in range(1, len(p))] or [0.0]
        dp = [i * p[i] for i in range(1, len(p))]
        while dp and dp[-1] == 0.0:
            dp.pop()
        pts = [a, b] + [r for r in _real_roots(dp) if a < r < b]
        vals = [_horner(p, s) for s in pts]
        # the size of the terms summed at the segment's far end: the rounding is relative to it
        scale = sum(abs(v) * far ** i for i, v in enumerate(p))
        pad = ROUNDING * scale
        lo[k], hi[k] = min(vals) - pad, max(vals) + pad
    return lo, hi


def _horner(p, s: float) -> float:
    acc = 0.0
    for v in reversed(p):
        acc = acc * s + v
    return acc


def _real_roots(d) -> list:
    """The real roots of d[0] + d[1] s (+ d[2] s^2), highest coefficient nonzero."""
    if len(d) == 2:
        return [-d[0] / d[1]]
    if len(d) == 3:
        disc = d[1] * d[1] - 4.0 * d[2] * d[0]
        if disc < 0.0:
            return []
        q = -0.5 * (d[1] + math.copysign(math.sqrt(disc), d[1]))   # no cancellation
        roots = [q / d[2]]
        if q != 0.0:
            roots.append(d[0] / q)
        return roots
    return []


def _piecewise(breaks, coeffs, order: int, length_s: float) -> TrajectoryEnclosure:
    los, his, tls, ths = [], [], [], []
    for i, c in enumerate(coeffs):
        t0, t1 = breaks[i], breaks[i + 1]
        pieces = max(1, int(math.ceil((t1 - t0) / length_s - 1e-9)))
        for m in range(pieces):
            a = (t1 - t0) * m / pieces
            b = (t1 - t0) * (m + 1) / pieces
            lo, hi = _cubic_range(c, a, b, order)
            los.append(lo)
            his.append(hi)
            tls.append(t0 + a)
            ths.append(t0 + b)
    x_lo = min(v[0] for v in los)
    x_hi = max(v[0] for v in his)
    return TrajectoryEnclosure(np.array(los), np.array(his), np.array(tls), np.array(ths), float(x_hi - x_lo), True)


def _fade_bounds(ramp_s: float, upto: int) -> list[float]:
    """sup over [0, ramp] of |e^(j)(t)|, j = 0..upto, for the smoothstep fade-in e(u) = 35 u^4
    - 84 u^5 + 70 u^6 - 20 u^7, u = t / ramp (control/trajectory_eval.sinusoid_at): each at
    the ends of [0, 1] or a real root of the next derivative."""
    e = np.polynomial.Polynomial([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])
    out = []
    for j in range(upto + 1):
        p = e.deriv(j) if j else e
        pts = [0.0, 1.0] + [float(r.real) for r in p.deriv().roots() if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
        out.append(max(abs(float(p(u))) for u in pts) * (1.0 + 1e-9) / ramp_s ** j)
    return out


def _sinusoid_slopes(tr: Sinusoid, order: int) -> list[float]:
    """L_k >= sup_t |x_1d^(k + 1)(t)|, k = 0..order: after the fade-in sum_i A_i w_i^(k+1);
    during it, by Leibniz's rule, sum_j C(k+1, j) sup|e^(j)| sum_i A_i w_i^(k+1-j)."""
    amp = [abs(a) for a, _ in tr._terms]
    w = [abs(v) for _, v in tr._terms]

    def s(m):
        return sum(a * wi ** m for a, wi in zip(amp, w))

    fade = _fade_bounds(tr.ramp_s, order + 1)
    out = []
    for k in range(order + 1):
        m = k + 1
        during = sum(comb(m, j) * fade[j] * s(m - j) for j in range(m + 1))
        out.append(max(s(m), during) * (1.0 + 1e-9))
    return out


def _samples(tr, order: int, sample_s: float, end_s: float):
    steps = max(2, int(math.ceil(end_s / sample_s - 1e-9)) + 1)
    ts = np.arange(steps) * sample_s
    ts[-1] = max(ts[-1], end_s)
    yd = np.array([list(tr.at(float(tk)))[: order + 1] for tk in ts])
    return ts, yd


def _widened_samples(tr, order: int, sample_s: float, end_s: float, slopes: list[float]) -> TrajectoryEnclosure:
    """Samples every ``sample_s`` over [0, ``end_s``], each segment's range widened by L_k h / 2
    with ``slopes[k]`` = L_k >= sup |x^(k + 1)| over the whole motion."""
    ts, yd = _samples(tr, order, sample_s, end_s)
    slopes = np.array(slopes)
    scale = np.abs(yd).max(axis=0) + slopes * sample_s
    los, his, tls, ths = [], [], [], []
    for a in range(0, len(ts) - 1, SEGMENT_SAMPLES):
        b = min(len(ts) - 1, a + SEGMENT_SAMPLES)
        part = yd[a:b + 1]
        gap = float(np.max(np.diff(ts[a:b + 1])))
        pad = slopes * gap / 2.0 + ROUNDING * 16 * scale
        los.append(part.min(axis=0) - pad)
        his.append(part.max(axis=0) + pad)
        tls.append(ts[a])
        ths.append(ts[b])
    stroke = float(yd[:, 0].max() - yd[:, 0].min())
    return TrajectoryEnclosure(np.array(los), np.array(his), np.array(tls), np.array(ths), stroke, True)


def _sampled(tr, order: int, sample_s: float, end_s: float) -> TrajectoryEnclosure:
    ts, yd = _samples(tr, order, sample_s, end_s)
    steps = len(ts)
    edges = list(range(0, steps, SEGMENT_SAMPLES)) + [steps]
    lo = np.empty((len(edges) - 1, order + 1))
    hi = np.empty_like(lo)
    for s, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        a0, b1 = max(0, a - 1), min(steps, b + 1)          # the neighbours on both sides
        part = yd[a0:b1]
        step = np.abs(np.diff(part, axis=0)).max(axis=0) if len(part) > 1 else 0.0
        lo[s], hi[s] = part.min(axis=0) - step, part.max(axis=0) + step
    t_lo = ts[np.array(edges[:-1])] - sample_s
    t_hi = ts[np.minimum(np.array(edges[1:]), steps - 1)] + sample_s
    stroke = float(yd[:, 0].max() - yd[:, 0].min())
    return TrajectoryEnclosure(lo, hi, t_lo, t_hi, stroke, False)
