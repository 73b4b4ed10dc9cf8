"""Sessions to the kernel's arrays and the kernel's outputs back to result rows.

``supported(session, kind)`` says whether the batch engine runs a session in a compiled loop:
the kernel here, or for the derived design (the electrical motor, and ``controller.design:
general`` on the rigid motor; DIARC, IARC, DARC) its generated loop (``runs_derived``,
batch/pack_derived.py); anything else (PID on the electrical motor, a realtime clock) runs
through the scalar loop in the same sweep (``motor_twin.batch.engine``). The plant's parameters are filled by ``plant/layout.py``, the
same arrays the scalar plant steps.
"""

from __future__ import annotations

import math

from functools import lru_cache

import numpy as np

from motor_twin.batch import kernel as K
from motor_twin.config import gamma_matrix
from motor_twin.control.excitation import session_windows
from motor_twin.control.online_excitation import hop_and_decay
from motor_twin.control.persistent_excitation import layout as pe_layout
from motor_twin.control.assumptions import design_delta_N
from motor_twin.control.compensation import form_code
from motor_twin.control.projection import face_subsets
from motor_twin.control.robust import rigid_theorem1
from motor_twin.control.trajectory import PiecewiseCubic, Sinusoid, session_cycles
from motor_twin.control.trajectory_eval import KIND_PIECEWISE, KIND_SINUSOID
from motor_twin.plant.disturbance import RandomStream, random_filters
from motor_twin.plant.layout import NPAR, disturbance_rows, fill_par, ripple_rows

KINDS = {"diarc": K.KIND_DIARC, "iarc": K.KIND_IARC, "darc": K.KIND_DARC, "pid": K.KIND_PID}


DERIVED_KINDS = ("diarc", "iarc", "darc")     # the laws the derived design's generated loop has


def supported(session, kind: str) -> str | None:
    """None when a compiled loop of the batch engine runs this session (the kernel, or the
    derived design's generated loop: ``runs_derived``), else why not (it then runs in the
    scalar loop)."""
    m = session.motor
    if kind not in KINDS:
        return f"controller {kind}"
    if session.clock != "lockstep":
        return "clock realtime"
    if m.model == "electrical" and kind not in DERIVED_KINDS:
        return f"motor.model electrical under {kind} (the derived design has no {kind} law)"
    return None


def runs_derived(session, kind: str) -> bool:
    """Whether a session ``supported`` runs in the derived design's generated loop
    (batch/pack_derived.py) rather than the kernel."""
    # the controller the scalar loop builds (control/registry.py): the derived design's for the
    # electrical motor and for ``design: general``, except PID, whose law is the hand-written one
    return session.motor.model == "electrical" or (session.controller.design != "hand" and kind != "pid")


COMBOS, NCOMBO = face_subsets(4)    # the projection's subsets of faces, p = 4


@lru_cache(maxsize=64)
def _trajectory(traj_cfg, duration_s):
    from motor_twin.control.trajectory import session_trajectory

    return session_trajectory(traj_cfg, duration_s)


def _trajectory_parts(session, n):
    """The trajectory, its windows and checkpoints, once per distinct trajectory."""
    trajectory = _trajectory(session.trajectory, session.duration_s)
    wins, checks = session_windows(session, trajectory, n)
    return trajectory, wins, checks


class Packed:
    """The arrays of one batch, row b for session b."""

    def __init__(self, items):
        self.items = items                  # [(session, kind)]
        B = len(items)
        parts = []
        for s, kind in items:
            n = session_cycles(s, _trajectory(s.trajectory, s.duration_s))
            parts.append((n,) + _trajectory_parts(s, n))
        self.parts = parts
        nb = max(len(p[1].breaks) if isinstance(p[1], PiecewiseCubic) else 1 for p in parts)
        nt = max(len(p[1].term_array) if isinstance(p[1], Sinusoid) else 1 for p in parts)
        nc = max(max(len(p[3]), 1) for p in parts)
        nrip = max(1, max(len(ripple_rows(s.motor)) for s, _ in items))
        nstep = max(1, max(sum(d.kind == "step" for d in s.motor.disturbances) for s, _ in items))
        nsine = max(1, max(sum(d.kind == "sine" for d in s.motor.disturbances) for s, _ in items))
        self.fp = np.zeros((B, K.NF))
        self.ip = np.zeros((B, K.NI), dtype=np.int64)
        self.par = np.zeros((B, NPAR))
        self.ripple = np.zeros((B, nrip, 3))
        self.steps = np.zeros((B, nstep, 2))
        self.sines = np.zeros((B, nsine, 3))
        has_random = any(d.kind == "random" for s, _ in items for d in s.motor.disturbances)
        # the held random disturbance of samples 1 .. n-1 (the plant's advances), per session
        self.randoms = np.zeros((B, max(p[0] for p in parts) if has_random else 1))
        self.breaks = np.zeros((B, nb))
        self.coeffs = np.zeros((B, max(nb - 1, 1), 4))
        self.terms = np.zeros((B, nt, 2))
        self.checks = np.full((B, nc), -1, dtype=np.int64)
        self.gram = np.zeros((B, nc, 10))
        self.pe_hops = [pe_layout(s)[0] for s, _ in items]
        self.pe_points = [p[0] // hop + 1 for p, hop in zip(parts, self.pe_hops)]
        self.pe_grid = np.zeros((B, max(self.pe_points), 10))
        self.out = np.zeros((B, K.NO))
        self.apriori = [None] * B              # Theorem1 of control.robust, per session
        for b, ((s, kind), part) in enumerate(zip(items, parts)):
            self._fill(b, s, kind, part)

    def _fill(self, b, s, kind, part):
        n, trajectory, wins, checks = part
        fp, ip = self.fp[b], self.ip[b]
        m, c, e = s.motor, s.controller, s.controller.estimator
        fp[K.F_TS] = s.period_s
        fp[K.F_FLIMIT], fp[K.F_FVEL], fp[K.F_RES] = m.force_limit, m.friction_velocity, s.encoder.resolution
        fill_par(self.par[b], m, s.encoder)
        _, steps, sines = disturbance_rows(m)
        rands = random_filters(m, s.period_s)
        fp[K.F_K1], fp[K.F_K2], fp[K.F_KS2] = c.k1, c.k2, c.ks2
        fp[K.F_GAMMA_D], fp[K.F_DC_MAX], fp[K.F_PID_HZ] = c.gamma_d, c.dc_max, c.pid_integral_hz
        fp[K.F_VEL_HZ], fp[K.F_PREVIEW] = c.velocity_filter_hz, c.preview_samples
        fp[K.F_FILTER_HZ], fp[K.F_ALPHA] = e.filter_hz, e.forgetting
        fp[K.F_RHO0], fp[K.F_RHO1], fp[K.F_RHOMAX] = e.rho0, e.rho1, e.rho_max
        fp[K.F_RATE_LIMIT], fp[K.F_MIN_SPEED] = e.rate_limit, e.min_speed
        fp[K.F_LAST_CYCLE] = trajectory.last_cycle_start(n / s.rate_hz)
        fp[K.F_DIST_BOUND] = design_delta_N(s)
        lo, hi = c.bounds.as_lists()
        fp[K.F_LO:K.F_LO + 4] = lo
        fp[K.F_HI:K.F_HI + 4] = hi
        fp[K.F_THETA0:K.F_THETA0 + 4] = c.initial.as_list()
        fp[K.F_GAMMA:K.F_GAMMA + 16] = np.array(gamma_matrix(e.gamma, "controller.estimator.gamma")).ravel()
        fp[K.F_DGAMMA:K.F_DGAMMA + 16] = np.array(gamma_matrix(c.darc_gamma, "controller.darc_gamma")).ravel()
        ip[K.I_N] = n
        ip[K.I_KIND] = KINDS[kind]
        ip[K.I_EST] = 0 if e.kind == "least_squares" else 1
        ip[K.I_SHAPE] = 0 if m.friction_shape == "tanh" else 1
        ip[K.I_COMP] = form_code(c.compensation)
        rip = ripple_rows(m)
        if rip:
            self.ripple[b, :len(rip)] = rip
        ip[K.I_NRAND] = len(rands)
        if steps:
            self.steps[b, :len(steps)] = steps
        if sines:
            self.sines[b, :len(sines)] = sines
        if rands:
            self.randoms[b, :n - 1] = RandomStream(rands, s.seed).take(n - 1)
        if isinstance(trajectory, PiecewiseCubic):
            ip[K.I_TRAJ_KIND] = KIND_PIECEWISE
            nb = len(trajectory.breaks)
            ip[K.I_NBREAK] = nb
            self.breaks[b, :nb] = trajectory.break_array
            self.coeffs[b, :nb - 1] = trajectory.coeff_array
            fp[K.F_TRAJ_END] = trajectory.end_position_m
        else:
            ip[K.I_TRAJ_KIND] = KIND_SINUSOID
            terms = trajectory.term_array
            ip[K.I_NTERM] = len(terms)
            self.terms[b, :len(terms)] = terms
            fp[K.F_TRAJ_RAMP] = trajectory.ramp_s
        self.apriori[b] = None
        if kind != "pid" and c.ks2 > 0:
            th1 = rigid_theorem1(s, trajectory, kind == "diarc")
            self.apriori[b] = th1
            fp[K.F_AP_LAM] = th1.lambda_v
            fp[K.F_AP_C1M1] = th1.weights[0] * th1.inertia[0]
            fp[K.F_AP_C2M2] = th1.weights[1] * th1.inertia[1]
            fp[K.F_AP_V0] = th1.v0
        ip[K.I_NCHECK] = len(checks)
        ip[K.I_PE_HOP] = self.pe_hops[b]
        # the estimator's online monitor: its own fold (control/online_excitation.py)
        ip[K.I_ON_HOP], fp[K.F_ON_DECAY] = hop_and_decay(s.period_s, c.estimator.pe_window_s)
        fp[K.F_KAPPA_P] = c.estimator.kappa_p
        self.checks[b, :len(checks)] = checks

    def kernel(self, serial: bool = False):
        """The compiled batch loop: over numba's threads, or (``serial``) on this thread alone."""
        return K.run_batch_serial if serial else K.run_batch_kernel

    def arguments(self) -> tuple:
        return (self.fp, self.ip, self.par, self.ripple, self.steps, self.sines, self.randoms, self.breaks,
                self.coeffs, self.terms, self.checks, self.gram, self.pe_grid, self.out, COMBOS, NCOMBO)

    def run(self, serial: bool = False) -> None:
        self.kernel(serial)(*self.arguments())
