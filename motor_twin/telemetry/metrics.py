"""Performance indexes of the ARC literature, from recorded signals.

e_M = max |z1| over the run; e_F = max |z1| over the last motion cycle; e_rms = rms z1;
u_rms = rms of the force command; c_u = rms(u_k - u_{k-1}) / rms(u), the control-chattering
index. Parameter errors are relative to the true value (or, where the truth is 0, to the
width of the configured bound).
"""

from __future__ import annotations

import math

import numpy as np


def tracking_metrics(t: np.ndarray, z1: np.ndarray, u: np.ndarray, last_cycle_start_s: float) -> dict:
    last = t >= last_cycle_start_s
    if not last.any():
        last = np.ones_like(t, dtype=bool)
    u_rms = float(np.sqrt(np.mean(u * u))) if len(u) else 0.0
    du = np.diff(u)
    du_rms = float(np.sqrt(np.mean(du * du))) if len(du) else 0.0
    return {
        "e_max_m": float(np.max(np.abs(z1))),
        "e_final_max_m": float(np.max(np.abs(z1[last]))),
        "e_rms_m": float(np.sqrt(np.mean(z1 * z1))),
        "u_rms": u_rms,
        "c_u": du_rms / u_rms if u_rms > 0 else 0.0,
    }


def parameter_errors(names, true, final, bounds_width) -> dict:
    err = []
    for tv, fv, w in zip(true, final, bounds_width):
        ref = abs(tv) if tv != 0 else w
        err.append(100.0 * abs(fv - tv) / ref if ref and math.isfinite(tv) else float("nan"))
    return {"names": list(names), "true": [float(v) for v in true],
            "final": [float(v) for v in final], "error_pct": err}


def percentile_us(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else 0.0
