"""Theorem 2 measured: the exponential rate at which the parameter error decays under PE.

Theorem 2 of Yao's DIARC paper: with parametric uncertainty only (Delta = 0) and the
regressor persistently exciting (47), theta_hat -> theta, at least exponentially (the proof's
appeal to the PE condition), and z -> 0. On a twin run the truth is known, so the decay is
measured: for each parameter the error e(t) = |theta_hat - theta| / (theta_max - theta_min)
(box widths, so the parameters compare), and its upper envelope E(t) = max_{s >= t} e(s),
which is what "decays at least exponentially" bounds. ln E is fitted by a straight line
ln E = c - r t by least squares over the decay: from the end of the transient (E first at
most ``TRANSIENT`` of its peak) to the floor (E first within ``FLOOR_FACTOR`` of its value
over the last ``FLOOR_S``, where quantization and the estimator's noise hold it). r is the
rate in 1/s, and the fit's residual (rms of ln E minus the line, in ln units: 0.1 is 10 %)
says how exponential the decay is. Without PE, or with a decay too short to fit, no rate.
"""

from __future__ import annotations

import numpy as np

TRANSIENT = 0.1            # the decay is fitted once E has fallen to this fraction of its peak
FLOOR_S = 1.0              # the last second of the run sets the floor
FLOOR_FACTOR = 3.0         # the fit stops where E is within this factor of the floor
MIN_DECAY_S = 0.5          # a shorter decay is not fitted
FIT_STEP_S = 0.01          # the envelope is fitted at this spacing


def envelope(e: np.ndarray) -> np.ndarray:
    """E(t) = max over s >= t of e(s)."""
    return np.maximum.accumulate(e[::-1])[::-1]


def fit_decay(t: np.ndarray, e: np.ndarray) -> dict:
    """The exponential fit of one error history (see the module docstring)."""
    env = envelope(np.abs(np.asarray(e, dtype=float)))
    t = np.asarray(t, dtype=float)
    out = {"rate_per_s": None, "residual": None, "from_s": None, "to_s": None, "floor": None,
           "ln_at_from": None}
    if len(t) < 3 or not np.all(np.isfinite(env)):
        return out
    floor = float(env[np.searchsorted(t, t[-1] - FLOOR_S)])
    peak_i = int(np.argmax(env))          # the envelope falls from its peak on
    peak = float(env[peak_i])
    out["floor"] = floor
    if peak <= 0 or peak <= FLOOR_FACTOR * floor:
        return out
    after = np.arange(peak_i, len(t))
    start = after[np.argmax(env[after] <= TRANSIENT * peak)] if np.any(env[after] <= TRANSIENT * peak) else None
    if start is None:
        return out
    stop = start + int(np.argmax(env[start:] <= FLOOR_FACTOR * floor))
    if t[stop] - t[start] < MIN_DECAY_S:
        return out
    step = max(1, int(round(FIT_STEP_S / (t[1] - t[0]))))
    idx = np.arange(start, stop + 1, step)
    tt, ly = t[idx], np.log(np.maximum(env[idx], 1e-300))
    slope, icpt = np.polyfit(tt, ly, 1)
    resid = float(np.sqrt(np.mean((ly - (icpt + slope * tt)) ** 2)))
    return out | {"rate_per_s": float(-slope), "residual": resid, "from_s": float(t[start]),
                  "to_s": float(t[stop]), "ln_at_from": float(icpt + slope * t[start])}


def convergence_report(session, t, theta, truth, names, persistently_exciting: bool,
                       z1_final_max_m: float) -> dict:
    """The ``convergence`` section: per parameter the fitted rate (null without PE), the
    fit's residual and interval, and the norm's; and whether Theorem 2 applies here."""
    m = session.motor
    lo, hi = session.controller.bounds.as_lists(tuple(names))
    width = np.array([b - a for a, b in zip(lo, hi)])
    err = (np.asarray(theta, dtype=float) - np.asarray(truth, dtype=float)) / width
    why = []
    if m.disturbances or m.ripple.amplitude or m.ripple.harmonics:
        why.append("uncertain nonlinearities present (Theorem 2 assumes Delta = 0)")
    if m.friction_model != "smooth":
        why.append("stiction is not in the model")
    if not persistently_exciting:
        why.append("the regressor is not persistently exciting (47)")
    fits = {n: fit_decay(t, err[:, j]) for j, n in enumerate(names)}
    norm = fit_decay(t, np.linalg.norm(err, axis=1))
    pe = persistently_exciting
    return {
        "theorem2_applies": not why,
        "not_applicable_because": "; ".join(why) if why else None,
        "rate_per_s": {n: (f["rate_per_s"] if pe else None) for n, f in fits.items()} if pe else None,
        "fit_residual": {n: f["residual"] for n, f in fits.items()},
        "fits": fits,
        "norm": norm,
        "z1_final_max_m": z1_final_max_m,
        "encoder_resolution_m": session.encoder.resolution,
    }
