"""Stick-slip friction for the rigid plant: Karnopp's stick condition, a Stribeck curve.

A real epoxy-core motor on its bearings does not creep: at rest it stays put while the
net external force is below the static friction. ``motor.friction_model: stiction`` gives
the plant that friction; the controller keeps its smooth model (viscous + Coulomb x Sf), so
the comparison runs with a friction the controller does not model.

Sliding with direction s (+1 or -1):

    M x'' = F_e(t, x) - B x' - s (Fc + (Fs - Fc) exp(-(x'/vs)^2))
    F_e(t, x) = u + dn + d(t) + Fr(x)                  (everything but friction)

(Stribeck curve with a Gaussian decay, the exponent 2 of Armstrong-Helouvry's survey;
Fs = ``motor.static_friction``, Fc = ``motor.coulomb``, vs = ``motor.stribeck_velocity``,
B = ``motor.viscous``.) Sticking: x' = 0 and x'' = 0 while |F_e| <= Fs; the bearing takes
whatever F_e is (Karnopp, "Computer simulation of stick-slip friction in mechanical dynamic
systems", 1985). Breakaway when |F_e| > Fs, in the direction of F_e.

Why not Karnopp's velocity band (|v| < dv counts as rest) or LuGre: both sample the
switching on the integrator's grid, so a fixed step either chatters around v = 0 or lets
the axis creep by the band's width each step. Here the switchings are events located
inside the fixed step: a sliding phase keeps its direction s fixed (the equation above is
then smooth, also for s v slightly < 0, so RK4 is accurate up to the crossing), and a
crossing of v = 0 is found by root finding on the RK4 step length; at that instant the
stick condition decides between sticking and reversing. While sticking nothing is
integrated; with a time-varying F_e (a sine disturbance, a step inside the sample) the
breakaway instant is found by bisection. One limitation: a stick phase checks F_e at
each substep's end, so a force that rises above Fs and falls back within one substep
(0.25 ms at 2 kHz with 2 substeps) is not seen.
"""

from __future__ import annotations

import math

# time resolution of the event search, s (the state is continuous there: v = 0 at a
# crossing, so an error in time of 1e-12 s moves x by far less than a femtometre)
_EVENT_TOL_S = 1e-12
_MAX_ITER = 100
_MAX_EVENTS = 1000     # zero crossings in one sample before the guard holds the axis


class StickSlip:
    """The stiction plant's integrator; ``advance`` replaces ``LinearMotor.advance``.

    It reads and writes the plant's state (``position_m``, ``velocity_m_s``, ``t_s``,
    ``applied_force_N``) so everything that samples a ``LinearMotor`` works unchanged.
    """

    def __init__(self, plant, motor):
        if motor.static_friction < motor.coulomb:
            raise ValueError("motor.static_friction must be >= motor.coulomb")
        self._p = plant
        self.coulomb_N = motor.coulomb
        self.static_N = motor.static_friction
        self._dfs = motor.static_friction - motor.coulomb
        self._inv_vs = 1.0 / motor.stribeck_velocity
        self.stuck = plant.velocity_m_s == 0.0       # a plant at rest starts stuck
        self.direction = 0 if self.stuck else (1 if plant.velocity_m_s > 0 else -1)
        self.counts = {"stick": 0, "breakaway": 0, "reversal": 0}
        self._c = 0.0           # u + dn (+ d when it is constant over the sample), N
        self._tv = False        # d(t) varies inside this sample

    # ------------------------------------------------------------------ the model

    def friction(self, v: float, s: int) -> float:
        """Sliding friction in direction s at velocity v, viscous included, N."""
        x = v * self._inv_vs
        return self._p.viscous * v + s * (self.coulomb_N + self._dfs * math.exp(-x * x))

    def external_force(self, t: float, x: float) -> float:
        """F_e: every force but friction (u + dn + d(t) + Fr(x)) for this sample's u, N."""
        f = self._c + self._p._disturbance(t) if self._tv else self._c
        for amp, k, ph in self._p._ripple:
            f += amp * math.sin(k * x + ph)
        return f

    def _acc(self, t: float, x: float, v: float, s: int) -> float:
        p = self._p
        y = v * self._inv_vs
        f = self._c - p.viscous * v - s * (self.coulomb_N + self._dfs * math.exp(-y * y))
        for amp, k, ph in p._ripple:
            f += amp * math.sin(k * x + ph)
        if self._tv:
            f += p._disturbance(t)
        return f / p.mass_kg

    def _rk4(self, t: float, x: float, v: float, h: float, s: int):
        """One classical RK4 step of length h of the sliding equation with direction s."""
        acc, hh = self._acc, 0.5 * h
        a1 = acc(t, x, v, s)
        x2, v2 = x + hh * v, v + hh * a1
        a2 = acc(t + hh, x2, v2, s)
        x3, v3 = x + hh * v2, v + hh * a2
        a3 = acc(t + hh, x3, v3, s)
        x4, v4 = x + h * v3, v + h * a3
        a4 = acc(t + h, x4, v4, s)
        return (x + h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0,
                v + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0)

    # ------------------------------------------------------------------ events

    def _crossing(self, t, x, v, h, s, v_end):
        """Step length in (0, h] at which the sliding velocity reaches 0, and x there.

        g(tau) = s * v(tau) (v(tau) from an RK4 step of length tau) is > 0 before the
        crossing and <= 0 at h. Illinois regula falsi; bisection while g(lo) = 0 (a phase
        that starts at rest has no slope information at lo yet).
        """
        lo, glo, hi, ghi, side = 0.0, s * v, h, s * v_end, 0
        for _ in range(_MAX_ITER):
            m = (lo * ghi - hi * glo) / (ghi - glo) if glo > 0.0 else 0.5 * (lo + hi)
            if not lo < m < hi:
                m = 0.5 * (lo + hi)
            vm = self._rk4(t, x, v, m, s)[1]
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
            if hi - lo < _EVENT_TOL_S or gm == 0.0:
                break
        return hi, self._rk4(t, x, v, hi, s)[0]

    def _breakaway(self, t, h, x):
        """Time in (0, h] at which |F_e| first exceeds Fs during a stick (F_e varies in time)."""
        lo, hi = 0.0, h
        while hi - lo > _EVENT_TOL_S:
            m = 0.5 * (lo + hi)
            if abs(self.external_force(t + m, x)) > self.static_N:
                hi = m
            else:
                lo = m
        return hi

    # ------------------------------------------------------------------ integration

    def advance(self, force_N: float, dt_s: float) -> None:
        """Hold the (limited) force for dt_s; integrate sliding phases by RK4 substeps,
        with sticking, breakaway and reversal as events inside the step."""
        p = self._p
        u = p.clamp(force_N)
        p.applied_force_N = u
        p._disturbance.advance()
        t0 = p.t_s
        self._tv = p._disturbance.has_sines or t0 < p._next_event_s < t0 + dt_s
        self._c = u + p.offset_N + (0.0 if self._tv else p._disturbance(t0))
        x, v = p.position_m, p.velocity_m_s
        if v != 0.0:                      # someone set the state: slide the way it moves
            self.stuck, self.direction = False, (1 if v > 0.0 else -1)
        elif not self.stuck and self.direction == 0:
            self.stuck = True
        h_sub = dt_s / p._substeps
        done, end = 0.0, dt_s * (1.0 - 1e-12)
        fs = self.static_N
        events = 0
        while done < end:
            h = min(h_sub, dt_s - done)
            t = t0 + done
            if self.stuck:
                fe = self.external_force(t, x)
                if abs(fe) > fs:                        # Karnopp: breaks away now
                    self.stuck, self.direction = False, (1 if fe > 0.0 else -1)
                    self.counts["breakaway"] += 1
                    continue
                if self._tv:
                    fe_end = self.external_force(t + h, x)
                    if abs(fe_end) > fs:                # breaks away inside this substep
                        done += self._breakaway(t, h, x)
                        self.stuck, self.direction = False, (1 if fe_end > 0.0 else -1)
                        self.counts["breakaway"] += 1
                        continue
                done = done + h if self._tv else dt_s    # F_e constant: stuck to the end
                continue
            s = self.direction
            x1, v1 = self._rk4(t, x, v, h, s)
            if s * v1 > 0.0:
                x, v = x1, v1
                done += h
                continue
            tau, x = self._crossing(t, x, v, h, s, v1)   # v reaches 0 at t + tau
            v = 0.0
            done += tau
            events += 1
            if events > _MAX_EVENTS:      # a guard, not physics (cannot happen with a
                self.stuck, self.direction = True, 0    # continuous F_e): rest to the end
                break                                   # of the sample rather than hang
            fe = self.external_force(t0 + done, x)
            if abs(fe) <= fs:
                self.stuck, self.direction = True, 0
                self.counts["stick"] += 1
            else:                                       # passes through 0: slides back
                self.direction = 1 if fe > 0.0 else -1
                self.counts["reversal"] += 1
        p.t_s += dt_s
        p.position_m, p.velocity_m_s = x, v
        if p.t_s >= p._next_event_s:
            p._update_truth()
