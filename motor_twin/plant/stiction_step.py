"""The stick-slip plant's step over the arrays of ``plant/layout.py`` (model: plant/stiction.py).

Sliding phases by RK4 substeps with the direction s held fixed; a crossing of v = 0 found by
root finding on the RK4 step length, where Karnopp's condition chooses between sticking and
reversing; a breakaway inside a stick found by bisection when F_e varies in time. Compiled by
numba: ``StickSlip`` (the scalar plant) and the batch kernel call this same code.
"""

from __future__ import annotations

import math

from numba import njit

from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.disturbance import disturbance_at
from motor_twin.plant.layout import (
    P_COUL, P_DFS, P_INV_STRIBECK, P_LIMIT, P_NRIPPLE, P_NSINE, P_OFFSET, P_STATIC, P_SUBSTEPS,
    P_VISC, S_APPLIED, S_DIRECTION, S_MASS, S_N_BREAKAWAY, S_N_REVERSAL, S_N_STICK, S_NEXT_EVENT,
    S_STUCK, S_T, S_V, S_X)
from motor_twin.plant.rigid_step import limit, update_truth

# time resolution of the event search, s (the state is continuous there: v = 0 at a
# crossing, so an error in time of 1e-12 s moves x by far less than a femtometre)
EVENT_TOL_S = 1e-12
MAX_ITER = 100
MAX_EVENTS = 1000     # zero crossings in one sample before the guard holds the axis
# exp(-y^2) is 0.0 in double precision from y^2 of about 745.2 (below half the least
# subnormal); glibc's exp reaches that 0.0 through its underflow path (errno and the error
# wrapper), several times a normal call, and a move faster than about 27 Stribeck velocities
# takes it at every stage of every substep
STRIBECK_ZERO = 750.0


@njit(cache=True, inline="always")
def stribeck_decay(y):
    """exp(-y^2), the Stribeck curve's fall at y = v / v_s: 0.0 without the call where exp
    gives 0.0 anyway (y^2 > STRIBECK_ZERO), so the floats are the same."""
    y2 = y * y
    return 0.0 if y2 > STRIBECK_ZERO else math.exp(-y2)


@leaf
def sliding_friction(par, v, s):
    """Sliding friction in direction s at velocity v, viscous included, N."""
    return par[P_VISC] * v + s * (par[P_COUL] + par[P_DFS] * stribeck_decay(v * par[P_INV_STRIBECK]))


@leaf
def external_force(par, ripple, steps, sines, c, tv, held, t, x):
    """F_e: every force but friction (u + dn + d(t) + Fr(x)) for this sample's c = u + dn
    (+ d when d is constant over the sample, ``tv`` false), N."""
    f = c + disturbance_at(t, par, steps, sines, held) if tv else c
    for q in range(int(par[P_NRIPPLE])):
        f += ripple[q, 0] * math.sin(ripple[q, 1] * x + ripple[q, 2])
    return f


@leaf
def _acc(par, ripple, steps, sines, c, tv, held, mass, t, x, v, s):
    f = c - par[P_VISC] * v - s * (par[P_COUL] + par[P_DFS] * stribeck_decay(v * par[P_INV_STRIBECK]))
    for q in range(int(par[P_NRIPPLE])):
        f += ripple[q, 0] * math.sin(ripple[q, 1] * x + ripple[q, 2])
    if tv:
        f += disturbance_at(t, par, steps, sines, held)
    return f / mass


@leaf
def _rk4(par, ripple, steps, sines, c, tv, held, mass, t, x, v, h, s):
    """One classical RK4 step of length h of the sliding equation with direction s."""
    hh = 0.5 * h
    a1 = _acc(par, ripple, steps, sines, c, tv, held, mass, t, x, v, s)
    x2, v2 = x + hh * v, v + hh * a1
    a2 = _acc(par, ripple, steps, sines, c, tv, held, mass, t + hh, x2, v2, s)
    x3, v3 = x + hh * v2, v + hh * a2
    a3 = _acc(par, ripple, steps, sines, c, tv, held, mass, t + hh, x3, v3, s)
    x4, v4 = x + h * v3, v + h * a3
    a4 = _acc(par, ripple, steps, sines, c, tv, held, mass, t + h, x4, v4, s)
    return (x + h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0,
            v + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0)


@leaf
def _crossing(par, ripple, steps, sines, c, tv, held, mass, t, x, v, h, s, v_end):
    """Step length in (0, h] at which the sliding velocity reaches 0, and x there.

    g(tau) = s * v(tau) (v(tau) from an RK4 step of length tau) is > 0 before the
    crossing and <= 0 at h. Illinois regula falsi; bisection while g(lo) = 0 (a phase
    that starts at rest has no slope information at lo yet).
    """
    lo, glo, hi, ghi, side = 0.0, s * v, h, s * v_end, 0
    for _ in range(MAX_ITER):
        m = (lo * ghi - hi * glo) / (ghi - glo) if glo > 0.0 else 0.5 * (lo + hi)
        if not lo < m < hi:
            m = 0.5 * (lo + hi)
        vm = _rk4(par, ripple, steps, sines, c, tv, held, mass, t, x, v, m, s)[1]
        gm = s * vm
        if gm > 0.0:
            lo, glo = m, gm
            if side == 1:
                ghi *= 0.5
            side = 1
        else:
            hi, ghi = m, gm
            if side == -1:
                glo *= 0.5
            side = -1
        if hi - lo < EVENT_TOL_S or gm == 0.0:
            break
    return hi, _rk4(par, ripple, steps, sines, c, tv, held, mass, t, x, v, hi, s)[0]


@leaf
def _breakaway(par, ripple, steps, sines, c, held, t, h, x):
    """Time in (0, h] at which |F_e| first exceeds Fs during a stick (F_e varies in time)."""
    lo, hi = 0.0, h
    while hi - lo > EVENT_TOL_S:
        m = 0.5 * (lo + hi)
        if abs(external_force(par, ripple, steps, sines, c, True, held, t + m, x)) > par[P_STATIC]:
            hi = m
        else:
            lo = m
    return hi


@leaf
def stick_slip_advance(state, par, ripple, steps, sines, command, dt, held):
    """Hold ``command`` (limited to the drive's force) for dt s; integrate sliding phases by
    RK4 substeps, with sticking, breakaway and reversal as events inside the step.
    ``held``: the band-limited random disturbance of this sample, N."""
    u = limit(command, par[P_LIMIT])
    state[S_APPLIED] = u
    t0 = state[S_T]
    nxt = state[S_NEXT_EVENT]
    tv = par[P_NSINE] > 0.0 or t0 < nxt < t0 + dt
    c = u + par[P_OFFSET] + (0.0 if tv else disturbance_at(t0, par, steps, sines, held))
    x, v, mass = state[S_X], state[S_V], state[S_MASS]
    stuck, direction = state[S_STUCK] != 0.0, int(state[S_DIRECTION])
    if v != 0.0:                      # someone set the state: slide the way it moves
        stuck, direction = False, (1 if v > 0.0 else -1)
    elif not stuck and direction == 0:
        stuck = True
    h_sub = dt / par[P_SUBSTEPS]
    done, end = 0.0, dt * (1.0 - 1e-12)
    fs = par[P_STATIC]
    events = 0
    while done < end:
        h = min(h_sub, dt - done)
        t = t0 + done
        if stuck:
            fe = external_force(par, ripple, steps, sines, c, tv, held, t, x)
            if abs(fe) > fs:                        # Karnopp: breaks away now
                stuck, direction = False, (1 if fe > 0.0 else -1)
                state[S_N_BREAKAWAY] += 1.0
                continue
            if tv:
                fe_end = external_force(par, ripple, steps, sines, c, tv, held, t + h, x)
                if abs(fe_end) > fs:                # breaks away inside this substep
                    done += _breakaway(par, ripple, steps, sines, c, held, t, h, x)
                    stuck, direction = False, (1 if fe_end > 0.0 else -1)
                    state[S_N_BREAKAWAY] += 1.0
                    continue
            done = done + h if tv else dt           # F_e constant: stuck to the end
            continue
        s = direction
        x1, v1 = _rk4(par, ripple, steps, sines, c, tv, held, mass, t, x, v, h, s)
        if s * v1 > 0.0:
            x, v = x1, v1
            done += h
            continue
        tau, x = _crossing(par, ripple, steps, sines, c, tv, held, mass, t, x, v, h, s, v1)
        v = 0.0                                     # v reaches 0 at t + tau
        done += tau
        events += 1
        if events > MAX_EVENTS:       # a guard, not physics (cannot happen with a continuous
            stuck, direction = True, 0      # F_e): rest to the end of the sample rather than hang
            break
        fe = external_force(par, ripple, steps, sines, c, tv, held, t0 + done, x)
        if abs(fe) <= fs:
            stuck, direction = True, 0
            state[S_N_STICK] += 1.0
        else:                                       # passes through 0: slides back
            direction = 1 if fe > 0.0 else -1
            state[S_N_REVERSAL] += 1.0
    state[S_STUCK] = 1.0 if stuck else 0.0
    state[S_DIRECTION] = direction
    state[S_T] += dt
    state[S_X], state[S_V] = x, v
    if state[S_T] >= state[S_NEXT_EVENT]:
        update_truth(state, par, steps)
