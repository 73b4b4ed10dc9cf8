"""Desired trajectories x_1d(t) with derivatives to order 3 (position, velocity, acceleration, jerk).

Each trajectory has ``at(t) -> (x, v, a, j)`` in plain floats, its natural ``duration_s``
and ``last_cycle_start_s`` (where the final motion cycle begins, for the e_F index).
"""

from __future__ import annotations

import csv
import math

import numpy as np

from motor_twin.config.safe_text import InputError, clip, quoted, read_utf8
from motor_twin.control.trajectory_error import TrajectoryError
from motor_twin.control.trajectory_eval import piecewise_at, sinusoid_at


class PiecewiseCubic:
    """x(t) = c0 + c1 s + c2 s^2 + c3 s^3 on [t_i, t_{i+1}), s = t - t_i; held after the end."""

    def __init__(self, breaks: list[float], coeffs: list[tuple[float, float, float, float]],
                 cycle_starts_s: list[float]):
        self.breaks = breaks
        self.coeffs = coeffs
        self.duration_s = breaks[-1]
        self.cycle_starts_s = cycle_starts_s
        self.last_cycle_start_s = cycle_starts_s[-1]
        c0, c1, c2, c3 = coeffs[-1]
        s = breaks[-1] - breaks[-2]
        self.end_position_m = c0 + c1 * s + c2 * s * s + c3 * s * s * s
        self.break_array = np.array(breaks, dtype=float)          # the batch kernel's tables
        self.coeff_array = np.array(coeffs, dtype=float).reshape(-1, 4)
        self._cursor = [0]

    def last_cycle_start(self, duration_s: float) -> float:
        """Start of the last motion cycle that is complete within ``duration_s`` (else 0)."""
        ends = self.cycle_starts_s[1:] + [self.duration_s]
        done = [s for s, e in zip(self.cycle_starts_s, ends) if e <= duration_s + 1e-9]
        return done[-1] if done else 0.0

    def at(self, t: float) -> tuple[float, float, float, float]:
        return piecewise_at(t, self.breaks, self.coeffs, len(self.breaks), self.end_position_m,
                            self._cursor)


def _scurve_times(distance: float, v_max: float, a_max: float, j_max: float):
    """Durations (Tj, Ta, Tv) of a symmetric 7-segment jerk-limited move and its peak a."""
    def accel_phase(v):
        # time to reach v from rest, and the peak acceleration used
        if v * j_max >= a_max * a_max:
            return a_max / j_max, v / a_max - a_max / j_max, a_max
        a = math.sqrt(v * j_max)
        return a / j_max, 0.0, a

    def travel(v):  # distance of accelerate-to-v plus decelerate-from-v
        tj, ta, _ = accel_phase(v)
        return v * (2.0 * tj + ta)

    v = v_max
    if travel(v) > distance:            # v_max not reached: find the peak speed
        lo, hi = 0.0, v_max
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if travel(mid) < distance else (lo, mid)
        v = lo
    tj, ta, a = accel_phase(v)
    tv = (distance - travel(v)) / v
    return tj, ta, max(tv, 0.0), a


def point_to_point(distance: float, v_max: float, a_max: float, j_max: float,
                   dwell_s: float, cycles: int) -> PiecewiseCubic:
    """Back-and-forth jerk-limited moves 0 -> distance -> 0 with dwells, ``cycles`` times."""
    tj, ta, tv, a = _scurve_times(distance, v_max, a_max, j_max)
    j = a / tj
    pattern = [(tj, j), (ta, 0.0), (tj, -j), (tv, 0.0), (tj, -j), (ta, 0.0), (tj, j)]
    breaks, coeffs = [0.0], []
    x = v_ = acc = 0.0
    t = 0.0
    cycle_starts = []

    def add(duration, jerk):
        nonlocal x, v_, acc, t
        if duration <= 0.0:
            return
        coeffs.append((x, v_, acc / 2.0, jerk / 6.0))
        s = duration
        x, v_, acc = (x + v_ * s + acc * s * s / 2.0 + jerk * s ** 3 / 6.0,
                      v_ + acc * s + jerk * s * s / 2.0,
                      acc + jerk * s)
        t += duration
        breaks.append(t)

    for _ in range(cycles):
        cycle_starts.append(t)
        for direction in (1.0, -1.0):
            for duration, jerk in pattern:
                add(duration, direction * jerk)
            v_ = acc = 0.0                      # exact rest: no round-off creep between moves
            x = distance if direction > 0 else 0.0
            add(dwell_s, 0.0)
    return PiecewiseCubic(breaks, coeffs, cycle_starts)


class Sinusoid:
    """Sum of sines x = e(t) * sum A_i sin(2 pi f_i t); one component is the plain sine.

    e(t) fades the motion in over the slowest period with a C3 smoothstep
    (35 s^4 - 84 s^5 + 70 s^6 - 20 s^7), so the trajectory starts at rest with continuous
    jerk: a sine that starts at full speed would ask the motor for an impossible step.
    """

    def __init__(self, amplitudes, frequencies_hz, duration_s: float):
        self._terms = [(a, 2.0 * math.pi * f) for a, f in zip(amplitudes, frequencies_hz)]
        self.term_array = np.array(self._terms, dtype=float).reshape(-1, 2)
        self.duration_s = duration_s
        self.ramp_s = 1.0 / min(frequencies_hz)
        self.last_cycle_start_s = self.last_cycle_start(duration_s)

    def last_cycle_start(self, duration_s: float) -> float:
        """Start of the last full period of the slowest component (after the fade-in)."""
        start = duration_s - self.ramp_s
        return start if start >= self.ramp_s else 0.0

    def at(self, t: float) -> tuple[float, float, float, float]:
        return sinusoid_at(t, self._terms, len(self._terms), self.ramp_s)


def from_csv(path: str) -> PiecewiseCubic:
    """A position profile from a CSV file with columns t_s, position_m (header optional).

    Interpolated by a C2 cubic spline (so jerk exists and is piecewise constant). The
    samples must be evenly spaced: a gap (a step over 1.5x the median) is refused.
    """
    from scipy.interpolate import CubicSpline

    try:
        lines = read_utf8(path).splitlines()
    except OSError as exc:
        raise TrajectoryError(f"trajectory.file: cannot read {clip(path)} ({exc.strerror})") from None
    except InputError as exc:
        raise TrajectoryError(f"{clip(path)}: {exc}") from None
    ts, xs = [], []
    for lineno, row in enumerate(csv.reader(lines), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            t, x = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            if lineno == 1 and not ts:
                continue                         # header
            raise TrajectoryError(f"{path}:{lineno}: expected two numbers t_s,position_m, "
                                  f"got {quoted(','.join(row[:3]) + (',...' if len(row) > 3 else ''))}") from None
        if not (math.isfinite(t) and math.isfinite(x)):
            raise TrajectoryError(f"{path}:{lineno}: values must be finite numbers")
        if ts and t <= ts[-1]:
            raise TrajectoryError(f"{path}:{lineno}: time {t:g} s does not increase "
                                  f"(previous {ts[-1]:g} s)")
        ts.append(t)
        xs.append(x)
    if len(ts) < 4:
        raise TrajectoryError(f"{path}: need at least 4 samples, got {len(ts)}")
    steps = sorted(b - a for a, b in zip(ts, ts[1:]))
    median = steps[len(steps) // 2]
    for i in range(1, len(ts)):
        if ts[i] - ts[i - 1] > 1.5 * median:
            raise TrajectoryError(f"{path}: gap of {ts[i] - ts[i - 1]:g} s before t = {ts[i]:g} s; "
                                  f"samples must be evenly spaced ({median:g} s)")
    spline = CubicSpline(ts, xs, bc_type="clamped")   # starts and ends at rest
    c = spline.c                                      # c[k, i] multiplies s^(3-k)
    coeffs = [(c[3, i], c[2, i], c[1, i], c[0, i]) for i in range(c.shape[1])]
    breaks = [float(b) - ts[0] for b in spline.x]
    duration = breaks[-1]
    # one cycle: the file; its last quarter stands for "the last motion cycle"
    return PiecewiseCubic(breaks, [tuple(map(float, k)) for k in coeffs], [0.0, 0.75 * duration])


# the span of a sine or multisine when the session gives no duration_s
DEFAULT_SPAN_S = 10.0


def session_trajectory(cfg, duration_s: float | None):
    """A session's desired trajectory: its ``trajectory`` section over ``duration_s``, or over
    DEFAULT_SPAN_S where the session leaves the length to the trajectory."""
    return build_trajectory(cfg, duration_s if duration_s is not None else DEFAULT_SPAN_S)


def default_trajectory(session):
    """The desired trajectory of ``session`` (the one rule every path uses)."""
    return session_trajectory(session.trajectory, session.duration_s)


def session_cycles(session, trajectory) -> int:
    """The cycles a session runs: over duration_s, else over the trajectory's own length."""
    duration = session.duration_s if session.duration_s is not None else trajectory.duration_s
    return max(1, int(round(duration * session.rate_hz)))


def build_trajectory(cfg, default_duration_s: float = DEFAULT_SPAN_S):
    """The trajectory of a session's ``trajectory`` section."""
    if cfg.kind == "point_to_point":
        return point_to_point(cfg.distance, cfg.v_max, cfg.a_max, cfg.j_max, cfg.dwell_s, cfg.cycles)
    if cfg.kind == "sine":
        return Sinusoid([cfg.amplitude], [cfg.frequency_hz], default_duration_s)
    if cfg.kind == "multisine":
        return Sinusoid(cfg.amplitudes, cfg.frequencies_hz, default_duration_s)
    if cfg.kind == "csv":
        return from_csv(cfg.file)
    if cfg.kind == "path":
        from motor_twin.control.path import PathCoordinate, XYPathCurve

        if cfg.path is None:
            raise TrajectoryError("trajectory.path: required when trajectory.kind is path (an XY path: "
                                  "kind, and that kind's keys)")
        return PathCoordinate(XYPathCurve(cfg.path), cfg.path_coordinate)
    raise TrajectoryError(f"trajectory.kind: unknown {quoted(cfg.kind)}")
