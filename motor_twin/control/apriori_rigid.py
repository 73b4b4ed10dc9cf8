"""Theorem 1 a priori for the rigid motor (n = 2): h over the box Omega and the state region.

The force-form error dynamics of the ARC laws (control/diarc.py) are

    M z2' = -(k2 + ks2) z2 + w,   z1' = -k1 z1 + z2,

and w depends on where the model compensation is evaluated (``controller.compensation``).
With theta_tilde = theta_hat - theta and e = z1' (the velocity error, x2 = x1d' + e):

* desired: phi = [x1d'', x1d', Sf(x1d'), -1], every row on the desired trajectory:
      w = phi' theta_tilde + (k1 M - B) e + A_f (Sf(x1d') - Sf(x1d' + e)) - dc_hat + Delta
* desired_velocity: phi = [x1d'' - k1 e, x1d', Sf(x1d'), -1] (the M row at the measured
  z1', the others at the desired velocity):
      w = phi' theta_tilde - B e + A_f (Sf(x1d') - Sf(x1d' + e)) - dc_hat + Delta
* state: phi = [x1d'' - k1 e, x1d' + e, Sf(x1d' + e), -1], the literal (20):
      w = phi' theta_tilde - dc_hat + Delta

h bounds |w| with every quantity the design does not know at its worst in Omega (P1: both
theta_hat and theta lie in the box, so |theta_tilde_j| <= theta_j,max - theta_j,min;
|k1 M - B| and B at their sup over the box, A_f <= A_f,max), |dc_hat| <= d_cM (21),
|Delta| <= delta (Assumption 2), along the desired trajectory and over the velocity errors
|e| <= E of a state region. The friction difference is bounded, not dominated: sup_v
|Sf(v + e) - Sf(v)| = 2 Sf(E / 2) <= 2 (control/compensation.py).

(28)-(29) with V = z1^2 / 2 + M_max z2^2 / 2 (the weight M_max, not the unknown M, so that V
has no jump at a payload change and holds for any M(t) in the box):

    V' <= -k1 z1^2 + z1 z2 - (M_max / M) k2 z2^2 + (M_max / M) eps_c
       <= -|z|' Q |z| + (M_max / M_min) eps_c,      Q = [[k1, -1/2], [-1/2, k2]],

so lambda_v = 2 lambda_min(D^-1/2 Q D^-1/2), D = diag(1, M_max), eps_v = (M_max / M_min) eps_c,
and V(t) <= exp(-lambda_v t) V(0) + eps_v / lambda_v (1 - exp(-lambda_v t)). From it, |z2| <=
Z2 = sqrt(2 Vbar / M_max), |z1| <= min(sqrt(2 Vbar), |z1(0)| + Z2 / k1) with Vbar the sup
of the bound, and |e| = |z2 - k1 z1| <= min(Z2 + k1 sqrt(2 Vbar), 2 Z2 + k1 |z1(0)|).

The state region is the bound's own: E_{j+1} = (the |e| the bound with h(E_j) implies),
from E_0 = 0. The map is increasing, so the iteration climbs to the least fixed point when
there is one; a region E slightly above it is then invariant (the state cannot leave it
without first reaching its edge, where the bound keeps it strictly inside), and the bound
is a priori. When h grows faster than the bound shrinks it (the loop gain of the map >= 1,
e.g. k1 times the mass range against k2 + ks2), no region closes: the report says so, and
gives the bound over the region assumed, E = what the bound with h along the desired
trajectory implies, which holds for a run as long as the run stays in it (checked).

The axis starts at rest where the trajectory starts: |z1(0)| <= one encoder increment,
z2(0) = 0, so V(0) <= res^2 / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from motor_twin.control.assumptions import design_delta_N
from motor_twin.control.compensation import DESIRED_VELOCITY, STATE, form_code, linear_difference_gain
from motor_twin.control.general.trajectory_enclosure import trajectory_enclosure
from motor_twin.control.lyapunov_bound import LyapunovBound
from motor_twin.plant.smooth_sign import smooth_sign

ITERATIONS = 400                  # fixed-point steps before the region is declared open
OPEN_AT_M_S = 1e3                 # a velocity error no motion of this axis reaches


@dataclass
class RigidApriori(LyapunovBound):
    """What the a priori bound at n = 2 is made of (the ``Theorem1`` fields of control.robust
    and the state region)."""
    h: list                       # [0, h2]: channel 1 (x1' = x2) is exact
    eps_c: list
    weights: list
    inertia: list                 # [1, M_max]: V = z1^2 / 2 + M_max z2^2 / 2
    lambda_v: float
    eps_v: float                  # (M_max / M_min) eps_c
    h_desired: float = 0.0        # the regressor part of h along the desired trajectory (E = 0)
    region_m_s: float = 0.0       # E: the velocity-error region h is taken over
    region_closes: bool = False   # E is the bound's own fixed point (the bound is a priori)
    loop_gain: float = math.nan   # d(implied E) / dE of the map at E
    v0: float = 0.0               # V(0) assumed
    z1_bound_m: float = math.inf
    z2_bound_m_s: float = math.inf
    compensation: str = "desired"
    k1: float = 0.0               # z1' = z2 - k1 z1, for the region check on data
    m_min: float = 1.0
    notes: list = field(default_factory=list)


_DESIRED: dict = {}


def _desired_samples(session, trajectory, sample_s: float):
    """Per time segment of the trajectory's enclosure (control/general/trajectory_enclosure.py),
    sup |x1d'|, sup |x1d''| and |Sf| at that speed (Sf is odd and increasing, so its sup over
    the segment is at the segment's largest speed), and whether the enclosure is proven: the
    sup of h over the motion is then at most the largest segment's, every instant included,
    not only the instants a sampling would see. Once per trajectory."""
    m = session.motor
    key = (session.trajectory, session.duration_s, m.friction_shape, m.friction_velocity, sample_s)
    if key not in _DESIRED:
        if len(_DESIRED) > 256:
            _DESIRED.clear()
        sf = smooth_sign(m.friction_shape, m.friction_velocity)
        enc = trajectory_enclosure(trajectory, 2, sample_s)
        vd = np.maximum(np.abs(enc.lo[:, 1]), np.abs(enc.hi[:, 1]))
        ad = np.maximum(np.abs(enc.lo[:, 2]), np.abs(enc.hi[:, 2]))
        _DESIRED[key] = (vd, ad, np.abs(np.array([sf(float(v)) for v in vd])), enc.proven)
    return _DESIRED[key]


def _lambda_min_2(p: float, q: float, r: float) -> float:
    return 0.5 * (p + r) - math.hypot(0.5 * (p - r), q)


def rigid_apriori(session, trajectory, fast_term: bool, sample_s: float = 1e-3) -> RigidApriori:
    m, c = session.motor, session.controller
    lo, hi = c.bounds.as_lists()
    w = [b - a for a, b in zip(lo, hi)]
    m_min, m_max = lo[0], hi[0]
    ratio = m_max / m_min
    sf = smooth_sign(m.friction_shape, m.friction_velocity)
    vd, ad, sfd, proven = _desired_samples(session, trajectory, sample_s)
    base = ad * w[0] + vd * w[1] + sfd * w[2] + w[3]
    h_desired = float(base.max())
    extra = (c.dc_max if fast_term else 0.0) + design_delta_N(session)
    code = form_code(c.compensation)
    state = code == STATE
    # the coefficient of |e|: theta_tilde_M's row (k1 e, desired_velocity only) and the
    # linear part of (phi_c - phi_x)' theta
    slope = (c.k1 * w[0] if code == DESIRED_VELOCITY else 0.0) + linear_difference_gain(code, c.k1, lo, hi)

    sf_vec = np.vectorize(sf, otypes=[float])

    def h_of(e: float) -> float:
        """h over the velocity errors |z1'| <= e (Sf odd and increasing: its worst is at |x1d'| + e)."""
        if state:
            grow = (c.k1 * w[0] + w[1]) * e + (np.abs(sf_vec(vd + e)) - sfd) * w[2]
            return float((base + grow).max()) + extra
        # desired, desired_velocity: the friction difference at its worst (see the docstring)
        return h_desired + slope * e + hi[2] * 2.0 * abs(sf(0.5 * e)) + extra

    p, r = c.k1, c.k2 / m_max
    q = -0.5 / math.sqrt(m_max)
    lam = 2.0 * _lambda_min_2(p, q, r)
    res = session.encoder.resolution
    v0 = 0.5 * res * res

    def implied(h: float):
        eps_c = h * h / (4.0 * c.ks2) if c.ks2 > 0 else math.inf
        vbar = max(v0, ratio * eps_c / lam)
        z2 = math.sqrt(2.0 * vbar / m_max)
        z1 = min(math.sqrt(2.0 * vbar), res + z2 / c.k1)
        return z1, z2, min(z2 + c.k1 * math.sqrt(2.0 * vbar), 2.0 * z2 + c.k1 * res)

    out = RigidApriori([0.0, math.inf], [0.0, math.inf], [1.0, 1.0], [1.0, m_max], lam, math.inf,
                       h_desired=h_desired, v0=v0, compensation=c.compensation, k1=c.k1, m_min=m_min)
    if not proven:
        out.notes.append("the desired trajectory is enclosed from samples (a margin that covers smooth "
                         "motion, not proven for this kind of trajectory)")
    if lam <= 0 or c.ks2 <= 0:
        out.notes.append("(28) does not hold for these gains" if lam <= 0 else "k_s2 = 0: no attenuation")
        return out
    e, closes = 0.0, False
    for _ in range(ITERATIONS):
        nxt = implied(h_of(e))[2]
        if nxt <= e * (1.0 + 1e-10):
            closes = True
            break
        e = nxt
        if e > OPEN_AT_M_S:
            break
    if closes:
        region = e * (1.0 + 1e-6)          # strictly above the fixed point: invariant
    else:
        region = implied(h_of(0.0))[2]
        out.notes.append("no state region closes: the bound is over the region assumed")
    h2 = h_of(region)
    gain = (implied(h_of(2.0 * region))[2] - implied(h_of(region))[2]) / region if region > 0 else 0.0
    eps_c = h2 * h2 / (4.0 * c.ks2)
    z1, z2, _ = implied(h2)
    out.h, out.eps_c, out.eps_v = [0.0, h2], [0.0, eps_c], ratio * eps_c
    out.region_m_s, out.region_closes, out.loop_gain = region, closes, gain
    out.z1_bound_m, out.z2_bound_m_s = z1, z2
    return out
