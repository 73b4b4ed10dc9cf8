"""The rigid plant's step, as one function over the arrays of ``plant/layout.py``.

    M x'' = u - B x' - Af Sf(x') + dn + Fr(x) + d(t)

The force u is held over the sample (zero-order hold) and the state advanced by fixed-step
RK4. Written in the subset of Python numba compiles: ``LinearMotor`` (plant/motor.py) and the
batch kernel (batch/kernel.py) call this same compiled code, so they give the same floats.
"""

from __future__ import annotations

import math

from numba import njit

from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.saturation import clamp
from motor_twin.plant.disturbance import disturbance_at
from motor_twin.plant.layout import (
    P_COUL, P_CONST_D, P_FAST, P_INV_VS, P_LIMIT, P_NRIPPLE, P_NSTEP, P_OFFSET,
    P_PAY_AT, P_PAY_MASS, P_SHAPE, P_SUBSTEPS, P_VISC, S_APPLIED, S_MASS, S_NEXT_EVENT,
    S_PAYLOAD_DUE, S_T, S_TRUTH_OFFSET, S_V, S_X)

TWO_OVER_PI = 2.0 / math.pi

limit = njit(cache=True, inline="always")(clamp)


@njit(cache=True, inline="always")
def smooth_sign(shape, v, inv_vs):
    """Sf(v): tanh(v / vs) (shape 0) or (2/pi) atan(v / vs) (shape 1), as friction.smooth_sign."""
    if shape == 0.0:
        return math.tanh(v * inv_vs)
    return TWO_OVER_PI * math.atan(v * inv_vs)


@leaf
def update_truth(state, par, steps):
    """The mass and the offset an estimator can see now (dn plus the constant and step
    disturbances in force), and the time of the next payload change or step."""
    t = state[S_T]
    if state[S_PAYLOAD_DUE] != 0.0 and t >= par[P_PAY_AT]:
        state[S_MASS] = par[P_PAY_MASS]
        state[S_PAYLOAD_DUE] = 0.0
    nstep = int(par[P_NSTEP])
    stepped = 0.0
    for q in range(nstep):
        if t >= steps[q, 0]:
            stepped += steps[q, 1]
    state[S_TRUTH_OFFSET] = par[P_OFFSET] + (par[P_CONST_D] + stepped)
    nxt = math.inf
    for q in range(nstep):
        if steps[q, 0] > t and steps[q, 0] < nxt:
            nxt = steps[q, 0]
    if state[S_PAYLOAD_DUE] != 0.0 and par[P_PAY_AT] < nxt:
        nxt = par[P_PAY_AT]
    state[S_NEXT_EVENT] = nxt


@leaf
def ripple_force(par, ripple, x):
    """Fr(x), the position-periodic force ripple, N."""
    f = 0.0
    for q in range(int(par[P_NRIPPLE])):
        f += ripple[q, 0] * math.sin(ripple[q, 1] * x + ripple[q, 2])
    return f


@njit(cache=True, inline="always")
def acceleration(par, ripple, steps, sines, mass, t, x, v, u, held):
    """x'' at (t, x, v) under the applied force u: the model equation, any friction shape."""
    f = (u - par[P_VISC] * v - par[P_COUL] * smooth_sign(par[P_SHAPE], v, par[P_INV_VS])
         + par[P_OFFSET] + disturbance_at(t, par, steps, sines, held))
    for q in range(int(par[P_NRIPPLE])):
        f += ripple[q, 0] * math.sin(ripple[q, 1] * x + ripple[q, 2])
    return f / mass


@njit(cache=True, inline="always")
def _rk4_fast(par, ripple, mass, x, v, c, h, substeps):
    """The RK4 of the general path, written out for tanh friction, at most one ripple
    harmonic and every state-independent force constant over the sample (folded into c):
    the twin's hot path, so nothing is called per stage."""
    minv, b, af, inv_vs = 1.0 / mass, par[P_VISC], par[P_COUL], par[P_INV_VS]
    if par[P_NRIPPLE] >= 1.0:
        amp, k, ph = ripple[0, 0], ripple[0, 1], ripple[0, 2]
    else:
        amp, k, ph = 0.0, 0.0, 0.0
    hh = 0.5 * h
    if amp == 0.0:
        # no ripple: its zero term left out (a sin call per stage, about 21 ns of a substep's
        # 143); adding that +/-0.0 changes no non-zero sum, so the floats are the same
        for _ in range(substeps):
            a1 = (c - b * v - af * math.tanh(v * inv_vs)) * minv
            v2 = v + hh * a1
            a2 = (c - b * v2 - af * math.tanh(v2 * inv_vs)) * minv
            v3 = v + hh * a2
            a3 = (c - b * v3 - af * math.tanh(v3 * inv_vs)) * minv
            v4 = v + h * a3
            a4 = (c - b * v4 - af * math.tanh(v4 * inv_vs)) * minv
            x += h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
            v += h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        return x, v
    for _ in range(substeps):
        a1 = (c - b * v - af * math.tanh(v * inv_vs) + amp * math.sin(k * x + ph)) * minv
        x2, v2 = x + hh * v, v + hh * a1
        a2 = (c - b * v2 - af * math.tanh(v2 * inv_vs) + amp * math.sin(k * x2 + ph)) * minv
        x3, v3 = x + hh * v2, v + hh * a2
        a3 = (c - b * v3 - af * math.tanh(v3 * inv_vs) + amp * math.sin(k * x3 + ph)) * minv
        x4, v4 = x + h * v3, v + h * a3
        a4 = (c - b * v4 - af * math.tanh(v4 * inv_vs) + amp * math.sin(k * x4 + ph)) * minv
        x += h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
        v += h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
    return x, v


@njit(cache=True, inline="always")
def rigid_advance(state, par, ripple, steps, sines, command, dt, held):
    """Hold ``command`` (limited to the drive's force) for dt s and integrate; ``held`` is
    the band-limited random disturbance of this sample, N."""
    u = limit(command, par[P_LIMIT])
    state[S_APPLIED] = u
    substeps = int(par[P_SUBSTEPS])
    h = dt / substeps
    x, v, mass, t = state[S_X], state[S_V], state[S_MASS], state[S_T]
    if par[P_FAST] != 0.0:
        c = u + par[P_OFFSET] + disturbance_at(t, par, steps, sines, held)
        x, v = _rk4_fast(par, ripple, mass, x, v, c, h, substeps)
    else:
        for _ in range(substeps):
            a1 = acceleration(par, ripple, steps, sines, mass, t, x, v, u, held)
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = acceleration(par, ripple, steps, sines, mass, t + 0.5 * h, x2, v2, u, held)
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = acceleration(par, ripple, steps, sines, mass, t + 0.5 * h, x3, v3, u, held)
            x4, v4 = x + h * v3, v + h * a3
            a4 = acceleration(par, ripple, steps, sines, mass, t + h, x4, v4, u, held)
            x += h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
            v += h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
            t += h
    state[S_T] += dt
    state[S_X], state[S_V] = x, v
    if state[S_T] >= state[S_NEXT_EVENT]:       # a payload change or a step is now in force
        update_truth(state, par, steps)


def encoder_counts(x, resolution):
    """Quantized position x (m) in encoder increments (floor, like an incremental counter)."""
    return math.floor(x / resolution + 1e-9)


encoder_counts_compiled = njit(cache=True, inline="always")(encoder_counts)
