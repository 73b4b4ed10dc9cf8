"""Where the model compensation's regressor is evaluated (``controller.compensation``).

The ARC laws of the motor (control/diarc.py, control/darc.py) compensate the model with
u_a1 = phi_c' theta_hat, eq. (20). With e = z1' the velocity error (x2 = x1d' + e) and the
true model's regressor phi_x = [x1d'' - k1 e, x1d' + e, Sf(x1d' + e), -1] (what M z2'
subtracts), the three forms are

    desired            phi_c = [x1d'',        x1d',     Sf(x1d'),     -1]   Yao's desired compensation
    desired_velocity   phi_c = [x1d'' - k1 e, x1d',     Sf(x1d'),     -1]   velocity rows only
    state              phi_c = phi_x                                        eq. (20) as written

and the error dynamics M z2' = -(k2 + ks2) z2 + w carry w = phi_c' theta_tilde +
(phi_c - phi_x)' theta - dc_hat + Delta. The difference term is

    desired            (k1 M - B) e + A_f (Sf(x1d') - Sf(x1d' + e))
    desired_velocity        - B e + A_f (Sf(x1d') - Sf(x1d' + e))
    state              0

Its linear part is bounded by sup over the box Omega of |k1 M - B| (resp. B_max) times |e|;
the friction part is bounded, not dominated: A_f Sf(v) rises by A_f over about 1 mm/s at a
reversal, a slope (Lipschitz constant A_f / v_s) far above any feedback gain, but
|Sf(v) - Sf(v + e)| <= 2 Sf(|e| / 2) <= 2, so it is at most 2 A_f,max. Theorem 1's h counts
both (``control/theorem1_step.lumped_uncertainty`` at run time, control/apriori_rigid.py a
priori).

Why the desired forms: the measured velocity is a differenced, quantized encoder signal,
and Sf(x2) amplifies its noise by the same slope at every reversal; on the desired
trajectory the friction and viscous rows are noise-free. The inertia row differs: k1 e is
feedback the law wants (alpha_1' = x1d'' - k1 z1'), so desired_velocity keeps it measured.
"""

from __future__ import annotations

from motor_twin.config import COMPENSATION_FORMS

DESIRED, DESIRED_VELOCITY, STATE = range(3)
CODES = {name: code for code, name in enumerate(COMPENSATION_FORMS)}


def form_code(name: str) -> int:
    """The integer the laws and the batch kernel switch on (``COMPENSATION_FORMS`` order)."""
    return CODES[name]


def inertia_row_and_velocity(code: int, k1: float, ad: float, vd: float, dz1: float):
    """(phi_c,M, the velocity the B and A_f rows take) for one sample."""
    if code == STATE:
        return ad - k1 * dz1, vd + dz1
    if code == DESIRED_VELOCITY:
        return ad - k1 * dz1, vd
    return ad, vd


def linear_difference_gain(code: int, k1: float, lo, hi) -> float:
    """sup over the box of the coefficient of |e| in (phi_c - phi_x)' theta, in N s/m:
    |k1 M - B| is linear in (M, B), so its extremes are at the corners (M_max, B_min) and
    (M_min, B_max)."""
    if code == DESIRED:
        return max(abs(k1 * hi[0] - lo[1]), abs(k1 * lo[0] - hi[1]))
    if code == DESIRED_VELOCITY:
        return hi[1]
    return 0.0
