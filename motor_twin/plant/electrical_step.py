"""The electrical plant's step over the arrays of ``plant/layout.py`` (model: plant/electrical.py).

    L i' = u - R i - Ke x'
    M x'' = Kf i - B x' - Af Sf(x') + dn + Fr(x) + d(t)

The voltage u is held over the sample and (x, v, i) advanced by fixed-step RK4. Compiled by
numba: ``ElectricalMotor`` (the scalar plant) and the batch kernel call this same code.
"""

from __future__ import annotations

import numpy as np

from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.layout import (
    P_CURRENT_RES, P_KE, P_KF, P_L, P_LIMIT, P_R, P_SUBSTEPS, S_APPLIED, S_I, S_MASS,
    S_NEXT_EVENT, S_T, S_V, S_VOLTAGE, S_X)
from motor_twin.plant.rigid_step import acceleration, limit, update_truth


@leaf
def measured_current(par, i):
    """The drive's current sensor: i rounded to its resolution (0: exact), A."""
    q = par[P_CURRENT_RES]
    return np.rint(i / q) * q if q > 0.0 else i


@leaf
def _derivs(par, ripple, steps, sines, mass, held, t, x, v, i, u):
    di = (u - par[P_R] * i - par[P_KE] * v) / par[P_L]
    a = acceleration(par, ripple, steps, sines, mass, t, x, v, par[P_KF] * i, held)   # under Kf i
    return v, a, di


@leaf
def electrical_advance(state, par, ripple, steps, sines, command, dt, held):
    """Hold ``command`` (a voltage, limited to the drive's) for dt s and integrate (x, v, i);
    the force the drive reports is Kf times the measured current. ``held``: the band-limited
    random disturbance of this sample, N."""
    if state[S_T] >= state[S_NEXT_EVENT]:
        update_truth(state, par, steps)
    u = limit(command, par[P_LIMIT])
    state[S_VOLTAGE] = u
    substeps = int(par[P_SUBSTEPS])
    h = dt / substeps
    t, x, v, i, mass = state[S_T], state[S_X], state[S_V], state[S_I], state[S_MASS]
    for _ in range(substeps):
        k1 = _derivs(par, ripple, steps, sines, mass, held, t, x, v, i, u)
        k2 = _derivs(par, ripple, steps, sines, mass, held, t + 0.5 * h, x + 0.5 * h * k1[0],
                     v + 0.5 * h * k1[1], i + 0.5 * h * k1[2], u)
        k3 = _derivs(par, ripple, steps, sines, mass, held, t + 0.5 * h, x + 0.5 * h * k2[0],
                     v + 0.5 * h * k2[1], i + 0.5 * h * k2[2], u)
        k4 = _derivs(par, ripple, steps, sines, mass, held, t + h, x + h * k3[0], v + h * k3[1],
                     i + h * k3[2], u)
        x += h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]) / 6.0
        v += h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]) / 6.0
        i += h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]) / 6.0
        t += h
    state[S_T] += dt
    state[S_X], state[S_V], state[S_I] = x, v, i
    state[S_APPLIED] = par[P_KF] * measured_current(par, i)
