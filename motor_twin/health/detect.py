"""Drift and step detectors on a parameter's standardised deviations from its baseline, and
their thresholds, set by simulation from a stated in-control run length.

z_k is the deviation of session k's estimate from the baseline's prediction at session k's
conditions, over the prediction's standard deviation (``baseline``). Two tests watch it:

- drift: a two-sided CUSUM, S+ = max(0, S+ + z - k), S- = max(0, S- - z - k), alarm when
  either passes h; its onset estimate is the session after the sum last left 0. k = 1.0, half
  a change of two standard deviations: with a baseline fitted on 20 sessions its errors make
  a smaller k walk up by itself, so h must be large; k = 1.0 gave the shortest delay for a
  drift of a third of a standard deviation a session at the same false-alarm rate (0.5: a
  median of 10 sessions; 1.0 and 1.5: 8).
- step: a change-point test for a shift of the mean at an unknown session within the last
  ``STEP_WINDOW`` sessions (the GLR of a mean shift with known variance):
  max over m <= STEP_WINDOW of |z_{n-m+1} + ... + z_n| / sqrt(m) > c. With the window of one
  session it asks whether the newest session jumped: a payload change, a crash.

A history's first alarm names its kind: a step when the change-point test fires out of a
quiet history (the CUSUM below half its threshold the session before), else a drift.

Thresholds. The baseline's mean, slope and spread are estimated from a few sessions (20 by
default), so z is not standard normal and successive z share the baseline's errors; no
textbook table holds. h and c are found by simulating healthy histories (normal estimates,
the same baseline fit on N sessions with the same number of condition terms) so that the
false-alarm rate per session is at most 1 / ARL for the whole axis, shared equally among
its parameters, and within a parameter 90 % to the drift test (``DRIFT_SHARE``), over every
horizon from the baseline's end (``HORIZONS``: a badly estimated baseline alarms early, so
the first tens of sessions set the thresholds). ``calibrate`` is deterministic
(a fixed seed) and cached; ``false_alarm_rate`` measures a threshold pair on fresh
histories, so the rate is checked, not assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CUSUM_K = 1.0
STEP_WINDOW = 1
DEFAULT_ARL = 1000.0            # healthy sessions per false alarm of the axis, at least
PARAMETERS_PER_AXIS = 4         # the false-alarm budget is shared among them ...
DRIFT_SHARE = 0.9               # ... and between the two tests: a step worth knowing is large
CAL_HISTORIES = 4000
CAL_SESSIONS = 1000


@dataclass(frozen=True)
class Thresholds:
    h: float                    # CUSUM decision interval
    c: float                    # change-point threshold
    arl: float                  # the in-control run length they were set for (axis sessions)
    baseline_n: int
    terms: int                  # regression terms of the baseline (1: the mean alone)


def cusum(z: np.ndarray, k: float = CUSUM_K) -> tuple[np.ndarray, np.ndarray]:
    """S+ and S- after each session (arrays over the last axis: several histories at once)."""
    z = np.asarray(z, dtype=float)
    hi, lo = np.zeros(z.shape), np.zeros(z.shape)
    sp = np.zeros(z.shape[:-1])
    sm = np.zeros(z.shape[:-1])
    for i in range(z.shape[-1]):
        sp = np.maximum(0.0, sp + z[..., i] - k)
        sm = np.maximum(0.0, sm - z[..., i] - k)
        hi[..., i], lo[..., i] = sp, sm
    return hi, lo


def step_statistic(z: np.ndarray, window: int = STEP_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """The change-point statistic after each session and the length m of the segment that
    maximises it (the change is estimated before session n - m + 1)."""
    z = np.asarray(z, dtype=float)
    n = z.shape[-1]
    best = np.zeros(z.shape)
    arg = np.ones(z.shape, dtype=np.int64)
    csum = np.concatenate([np.zeros(z.shape[:-1] + (1,)), np.cumsum(z, axis=-1)], axis=-1)
    for m in range(1, window + 1):
        if m > n:
            break
        seg = np.abs(csum[..., m:] - csum[..., :-m]) / math.sqrt(m)      # segments ending at m-1 .. n-1
        pad = np.zeros(z.shape[:-1] + (m - 1,))
        val = np.concatenate([pad, seg], axis=-1)
        better = val > best
        best = np.where(better, val, best)
        arg = np.where(better, m, arg)
    return best, arg


def _healthy_z(rng, histories: int, n_base: int, sessions: int, terms: int) -> np.ndarray:
    """Standardised deviations of healthy histories, each with its own baseline fit."""
    y = rng.standard_normal((histories, n_base + sessions))
    x = np.ones((histories, n_base + sessions, terms))
    if terms > 1:
        x[:, :, 1:] = rng.standard_normal((histories, n_base + sessions, terms - 1))
    xb, yb = x[:, :n_base], y[:, :n_base]
    xtx_inv = np.linalg.inv(np.einsum("hni,hnj->hij", xb, xb))
    beta = np.einsum("hij,hnj,hn->hi", xtx_inv, xb, yb)
    resid = yb - np.einsum("hni,hi->hn", xb, beta)
    s2 = (resid ** 2).sum(axis=1) / max(1, n_base - terms)
    xm, ym = x[:, n_base:], y[:, n_base:]
    lev = np.einsum("hni,hij,hnj->hn", xm, xtx_inv, xm)
    return (ym - np.einsum("hni,hi->hn", xm, beta)) / np.sqrt(s2[:, None] * (1.0 + lev))


def _per_test_probability(arl: float, sessions: int, share: float) -> float:
    rate = share / (arl * PARAMETERS_PER_AXIS)
    return 1.0 - math.exp(-rate * sessions)           # an alarm within `sessions` at that rate


HORIZONS = (20, 50, 100, 200, 500, 1000)


def _threshold(stat: np.ndarray, arl: float, share: float, horizons=HORIZONS) -> float:
    """The least threshold whose alarms, counted from the baseline's end over each horizon,
    keep the rate: a history whose baseline came out badly alarms early, so the rate over
    the first sessions is the binding one, not the rate over a thousand."""
    run_max = np.maximum.accumulate(stat, axis=1)
    return float(max(np.quantile(run_max[:, m - 1], 1.0 - _per_test_probability(arl, m, share))
                     for m in horizons if m <= stat.shape[1]))


@lru_cache(maxsize=16)
def calibrate(baseline_n: int, terms: int = 1, arl: float = DEFAULT_ARL) -> Thresholds:
    """h and c for which a healthy history alarms at most once in arl * 8 sessions per test."""
    rng = np.random.default_rng(20261221)
    z = _healthy_z(rng, CAL_HISTORIES, baseline_n, CAL_SESSIONS, terms)
    hi, lo = cusum(z)
    h = _threshold(np.maximum(hi, lo), arl, DRIFT_SHARE)
    c = _threshold(step_statistic(z)[0], arl, 1.0 - DRIFT_SHARE)
    return Thresholds(h=h, c=c, arl=arl, baseline_n=baseline_n, terms=terms)


DESIGN_HISTORIES = 3000
_DESIGNS: dict = {}


def calibrate_design(x_base: np.ndarray, x_mon: np.ndarray, arl: float = DEFAULT_ARL) -> Thresholds:
    """Thresholds for one history's own conditions: the baseline's design rows and the
    monitored sessions' rows (as the baseline predicts them). A condition that moves slowly
    (a season, a temperature cycle as long as the baseline) turns the slope's estimation
    error into a slow wave in every later deviation, which a CUSUM sums: healthy histories
    simulated with these very rows keep the rate where independent conditions would not.
    Never below the thresholds for independent conditions (``calibrate``); with fewer
    monitored sessions than the shortest horizon those are used alone."""
    x_base, x_mon = np.asarray(x_base, dtype=float), np.asarray(x_mon, dtype=float)
    n, terms = x_base.shape
    base = calibrate(n, terms, arl)
    m = len(x_mon)
    if terms == 1 or m < HORIZONS[0]:
        return base
    key = (x_base.tobytes(), x_mon.tobytes(), arl)
    if key not in _DESIGNS:
        if len(_DESIGNS) > 512:
            _DESIGNS.clear()
        rng = np.random.default_rng(20261222)
        y = rng.standard_normal((DESIGN_HISTORIES, n + m))
        inv = np.linalg.pinv(x_base.T @ x_base)
        beta = y[:, :n] @ x_base @ inv.T                          # (histories, terms)
        s2 = ((y[:, :n] - beta @ x_base.T) ** 2).sum(axis=1) / max(1, n - terms)
        lev = np.einsum("ni,ij,nj->n", x_mon, inv, x_mon)
        z = (y[:, n:] - beta @ x_mon.T) / np.sqrt(s2[:, None] * (1.0 + lev[None, :]))
        hi, lo = cusum(z)
        horizons = tuple(h for h in HORIZONS if h <= m) + ((m,) if m not in HORIZONS else ())
        h = _threshold(np.maximum(hi, lo), arl, DRIFT_SHARE, horizons)
        c = _threshold(step_statistic(z)[0], arl, 1.0 - DRIFT_SHARE, horizons)
        _DESIGNS[key] = Thresholds(h=max(h, base.h), c=max(c, base.c), arl=arl, baseline_n=n, terms=terms)
    return _DESIGNS[key]


def false_alarm_rate(th: Thresholds, histories: int = 4000, sessions: int = 1000, seed: int = 7) -> float:
    """Measured false alarms per parameter-session of fresh healthy histories (each history
    counted up to its first alarm, as a monitor latches)."""
    rng = np.random.default_rng(seed)
    z = _healthy_z(rng, histories, th.baseline_n, sessions, th.terms)
    hi, lo = cusum(z)
    alarm = (np.maximum(hi, lo) > th.h) | (step_statistic(z)[0] > th.c)
    first = np.where(alarm.any(axis=1), alarm.argmax(axis=1) + 1, sessions)
    return float(alarm.any(axis=1).sum() / first.sum())


@dataclass
class Alarm:
    kind: str            # drift | step
    index: int           # position in the monitored series where it fired
    since_index: int     # where the change is estimated to begin
    direction: int       # +1 up, -1 down


def first_alarm(z: np.ndarray, th: Thresholds) -> Alarm | None:
    """The first alarm of one history's monitored deviations, or None."""
    z = np.asarray(z, dtype=float)
    if not len(z):
        return None
    hi, lo = cusum(z)
    stat, seg = step_statistic(z)
    for i in range(len(z)):
        step = stat[i] > th.c
        drift = hi[i] > th.h or lo[i] > th.h
        # a jump out of a quiet history is a step; one on top of a change already summing
        # up (the CUSUM past half its threshold the session before) is that change, a drift
        building = i > 0 and max(hi[i - 1], lo[i - 1]) > 0.5 * th.h
        if step and not building:
            m = int(seg[i])
            total = float(z[i - m + 1:i + 1].sum())
            return Alarm("step", i, i - m + 1, 1 if total > 0 else -1)
        if drift or step:
            up = hi[i] >= lo[i]
            s = hi if up else lo
            start = i
            while start > 0 and s[start - 1] > 0:
                start -= 1
            return Alarm("drift", i, start, 1 if up else -1)
    return None
