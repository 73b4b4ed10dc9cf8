"""The robust performance condition (13)/(22) and the bound (29) of Theorem 1, for the motor.

With the force-form error dynamics of the ARC designs,

    M z2' = -(k2 + ks2) z2 + w,    |w| <= h,
    w = -phi_c' theta_tilde - dc_tilde + Delta*   (parameter, fast-term and model errors)

the robust term satisfies z2 (-ks2 z2 + w) <= h^2 / (4 ks2) = eps_c: condition (22) with
attenuation eps_c for a constant k_s2. With V = M z2^2 / 2 this gives
V' <= -(2 k2 / M) V + eps_c, hence (Comparison Lemma, as for (29))

    z2(t)^2 <= exp(-lambda t) z2(0)^2 + (eps_c / k2) (1 - exp(-lambda t)),  lambda = 2 k2 / M_max

and, since z1' = -k1 z1 + z2, |z1| <= exp(-k1 t) |z1(0)| + sup|z2| / k1.

h is evaluated along the run from the configured bounds (Assumption 1) and the recorded
signals: |phi_c,i| times the width of theta_i's bound, the fast term's bound d_cM, the
difference between the compensation on desired and actual velocity, and a bound on the
disturbances of the session (ripple amplitudes, constant, step and sine magnitudes,
4 sigma of random ones). This is continuous-time theory: sampling, delay and quantization
are not in it, so the check is meaningful only where the bound is not tight.
"""

from __future__ import annotations

import math

import numpy as np

from motor_twin.friction import smooth_sign


def disturbance_bound_N(motor) -> float:
    """sup |Delta| over the session: ripple plus every configured disturbance (Assumption 2)."""
    total = motor.ripple.amplitude + sum(h.amplitude for h in motor.ripple.harmonics)
    for d in motor.disturbances:
        if d.kind in ("constant", "step"):
            total += abs(d.value)
        elif d.kind == "sine":
            total += d.amplitude
        else:
            total += 4.0 * d.amplitude
    return total


def lumped_uncertainty_N(session, trajectory, t: np.ndarray, z1: np.ndarray, z2: np.ndarray,
                         fast_term: bool) -> np.ndarray:
    """h(t): a bound on |w| of the error dynamics at each recorded sample, in N."""
    c = session.controller
    lo, hi = c.bounds.as_lists()
    width = [h - l for l, h in zip(lo, hi)]
    preview = c.preview_samples * session.period_s
    ff = np.array([trajectory.at(float(tk) + preview) for tk in t])
    vd, ad = ff[:, 1], ff[:, 2]
    dz1 = z2 - c.k1 * z1
    sf = np.vectorize(smooth_sign(session.motor.friction_shape, session.motor.friction_velocity))
    h = (np.abs(ad - c.k1 * dz1) * width[0] + np.abs(vd) * width[1] + np.abs(sf(vd)) * width[2]
         + width[3])
    # compensation evaluated on the desired velocity instead of the actual one
    h += hi[1] * np.abs(dz1) + hi[2] * np.abs(sf(vd + dz1) - sf(vd))
    if fast_term:
        h += c.dc_max
    return h + disturbance_bound_N(session.motor)


def theorem1_report(session, trajectory, t, z1, z2, fast_term: bool) -> dict:
    """The attenuation bought by k_s2 and the resulting bounds, next to what was measured."""
    c = session.controller
    if c.ks2 <= 0 or len(t) == 0:
        return {}
    h = lumped_uncertainty_N(session, trajectory, t, z1, z2, fast_term)
    h_max = float(h.max())
    eps_c = h_max ** 2 / (4.0 * c.ks2)
    lo, hi = c.bounds.as_lists()
    lam = 2.0 * c.k2 / hi[0]
    z2_0 = abs(float(z2[0]))
    z2_bound = np.sqrt(np.exp(-lam * t) * z2_0 ** 2 + eps_c / c.k2 * (1.0 - np.exp(-lam * t)))
    z2_sup = math.sqrt(max(z2_0 ** 2, eps_c / c.k2))
    z1_bound = np.exp(-c.k1 * t) * abs(float(z1[0])) + z2_sup / c.k1
    return {
        "h_max_N": h_max,
        "eps_c_W": eps_c,
        "z2_bound_m_s": float(z2_bound.max()),
        "z1_bound_m": float(z1_bound.max()),
        "z2_max_m_s": float(np.max(np.abs(z2))),
        "z1_max_m": float(np.max(np.abs(z1))),
        "within_bound": bool(np.all(np.abs(z2) <= z2_bound * (1 + 1e-9))
                             and np.all(np.abs(z1) <= z1_bound * (1 + 1e-9))),
    }
