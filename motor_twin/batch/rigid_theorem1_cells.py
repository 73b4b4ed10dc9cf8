"""The t1_* and t1ap_* cells of a rigid (n = 2) session's row from a compiled loop's running
values: control/robust._rigid_report and _apriori_check at n = 2, as both compiled loops (the
hand kernel, batch/kernel.py, and the derived design's, batch/kernel_derived.py) leave them.

Both loops run the same per-sample check (batch/compiled_control.rigid_theorem1_sample, over
control/theorem1_step.py) and keep the same maxima, so the cells are built here once for both.
"""

from __future__ import annotations

import math

from motor_twin.control.theorem1_step import run_time_bounds


def run_time_cells(controller, h_max, z1_0, z2_0, trip_sample, margin, z1_max, z2_max, ts) -> dict:
    """control.robust._rigid_report from the running maxima and the per-sample check (the
    bounds' sup over the run sits at the run's h_max); ``trip_sample``: the first sample outside
    the run-time bound (negative: none); ``controller``: the session's controller settings."""
    c = controller
    lo, hi = c.bounds.as_lists()
    h_max = float(h_max)
    eps_c, z2_sup, z1_sup = run_time_bounds(h_max, float(z1_0), float(z2_0), c.k1, c.k2, c.ks2, hi[0] / lo[0])
    trip = int(trip_sample)
    margin = float(margin)
    return {"t1_h_max_N": h_max, "t1_eps_c_W": eps_c, "t1_z2_bound_m_s": z2_sup,
            "t1_z1_bound_m": z1_sup, "t1_z2_max_m_s": float(z2_max),
            "t1_z1_max_m": float(z1_max), "t1_within_bound": trip < 0,
            "t1_tripped_at_s": trip * ts if trip >= 0 else math.nan,
            "t1_margin": margin if math.isfinite(margin) else math.nan}


def apriori_cells(th1, required, z1_max, dz1_max) -> dict:
    """control.robust._apriori_check at n = 2: ``th1`` the a priori bound
    (control/apriori_rigid.py), ``required`` the least eps_v / lambda_v for which every sample
    was inside (29), ``z1_max`` and ``dz1_max`` the run's max |z1| and |z1'|."""
    lam, eps_v = th1.lambda_v, th1.eps_v
    cells = {"t1ap_lambda_v_1_s": float(lam), "t1ap_eps_v_W": float(eps_v),
             "t1ap_region_closes": bool(th1.region_closes)}
    if lam <= 0 or not math.isfinite(eps_v):          # (28) fails: no bound
        return cells | {"t1ap_z1_bound_m": math.inf, "t1ap_bound_m": math.inf, "t1ap_within_bound": False}
    tol = 1.0 + 1e-9
    within = (eps_v / lam >= required and z1_max <= th1.z1_bound_m * tol and dz1_max <= th1.region_m_s * tol)
    return cells | {"t1ap_z1_bound_m": th1.z1_bound_m, "t1ap_bound_m": th1.z1_bound_m,
                    "t1ap_within_bound": bool(within)}
