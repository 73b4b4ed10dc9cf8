"""DIARC, IARC and DARC for any declared system, evaluated from the compiled design.

One step at t_k (same interface and timing as the hand-written n = 2 law):

1. Measured errors at t_k: e_1 = x_1 - x_1d(t_k) from the encoder; a ``difference`` state
   (velocity) gives e_2 = D[x_1] - D[x_1d] with D the same backward difference + low-pass
   on both (the desired signal carries the same lag); a ``reported`` state
   (current = force actual / Kf) gives e_j = x_j - x_jd(t_k).
2. The command is applied over [t_{k+1}, t_{k+2}), so the law is evaluated at the preview
   instant t_p = t_k + preview * Ts with the errors carried: x_j = x_jd(t_p) + e_j. For the
   rigid motor this is exactly the hand-written law (u_a1 with x1d'', x1d', Sf(x1d') at
   t_p; z1, z2 from the measured errors). Steps 2-3 are one compiled call (derive.py's
   step_law: the desired chain x_jd at t_p and t_k is inside it).
3. u, z_1..z_n = compiled law (eq. 20, 27); u limited to the drive's output range.
4. Fast terms dc_hat_i += Ts * Proj(gamma_di z_i), |dc_hat_i| <= d_ciM (eq. 21).
5. Indirect estimator (section 3.3) on the actual dynamics; DARC instead adapts theta_hat
   with tau = -sum_i w_i z_i (w_i: regressor of theta_tilde in step i, derived).

Units: the rigid motor's command is a force in N; the electrical motor's is a voltage in V
(the recorder's "force_cmd_N" column then holds volts).
"""

from __future__ import annotations

from motor_twin.control.base import Controller
from motor_twin.control.general.estimator import GeneralRegressor
from motor_twin.control.general.step import direct_gain, fast_terms_step
from motor_twin.control.projection import adapt_step
from motor_twin.control.theorem1_order_n_step import Z3_CHANNEL

_TRAJECTORY_ORDER = 3    # control.trajectory gives x, v, a, j


class GeneralDIARC(Controller):
    kind = "diarc"
    fast_adaptation = True

    def __init__(self, trajectory, period_s, cfg, command_limit, compiled, estimator,
                 parameter_names, gamma_d, dc_max, filter_hz):
        super().__init__(trajectory, period_s, cfg, command_limit)
        d = compiled.derivation
        sys_ = d.parsed.system
        self.n = n = sys_.n
        if n > _TRAJECTORY_ORDER:
            raise ValueError(f"{sys_.name}: n = {n} needs desired derivatives to order {n}; "
                             f"the trajectories give order {_TRAJECTORY_ORDER}")
        for j, ch in enumerate(sys_.channels):
            if ch.sensor == "difference" and j != 1:
                raise ValueError(f"{sys_.name}: a difference sensor is supported for x_2 only")
        self.compiled = compiled
        self._law = compiled.step_law
        self._sensor = [c.sensor for c in sys_.channels]
        self._gain = [c.reported_gain for c in sys_.channels]
        self._reported = any(s == "reported" for s in self._sensor)
        self.parameter_names = tuple(parameter_names)
        self.gamma_d = list(gamma_d) if self.fast_adaptation else [0.0] * n
        self.dc_max = list(dc_max)
        self.dc = [0.0] * n
        self.z = [0.0] * n
        self.estimator = estimator
        if estimator is not None:
            self.theta = estimator.theta            # shared list, updated in place
            self.regressor = GeneralRegressor(compiled, period_s, filter_hz)
            if hasattr(estimator, "set_supports"):
                estimator.set_supports(self.regressor.supports)
        self._u_hist = [0.0, 0.0]                   # commands of steps k-1, k-2
        self._t_prev = 0.0
        self._recorder = None
        self._z3_buf = None                         # the recorder's z3 channel (n >= 3)

    def attach_recorder(self, recorder) -> None:
        """z3 as a recorder channel (Z3_CHANNEL, the current error in A for the electrical
        motor), for Theorem 1's run-time check of V with every z_i (control/robust.py)."""
        if self.n >= 3:
            self._recorder = recorder
            self._z3_buf = recorder.add_channel(Z3_CHANNEL)

    def _inputs(self, t, position_m, force_actual_N):
        """The step law's arguments (derive.py: step_law) and the sampled states for the estimator."""
        tr = self.track
        tr.update(t, position_m)
        n = self.n
        head = [0.0] * n
        samples = [None] * n
        for j, sensor in enumerate(self._sensor):
            if sensor == "position":
                head[j] = tr.z1                       # e_1 = x_1 - x_1d(t_k)
                samples[j] = position_m
            elif sensor == "difference":
                head[j] = tr.dz1                      # D[x_1] - D[x_1d]: the same lag on both
            else:
                head[j] = samples[j] = force_actual_N / self._gain[j]
        args = [*head, *self.theta, *self.dc, *tr.ff[: n + 1], t + tr.preview_s]
        if self._reported:
            args += [*tr.now[: n + 1], t]
        return args, samples

    def step(self, t, position_m, force_actual_N):
        args, samples = self._inputs(t, position_m, force_actual_N)
        out = self._law(*args)                                                          # (20), (27)
        u = self.limit(out[0])
        self._fast(out)
        self._estimate(t, samples, force_actual_N)
        self._finish(out, u)
        return u

    def _fast(self, out):
        fast_terms_step(self.dc, out, self.gamma_d, self.dc_max, self.dt, self.n)               # (21)

    def _applied_input(self, force_actual_N):
        """Input applied over [t_{k-1}, t_k): the drive reports it for a force drive; for a
        voltage drive it is the command of step k-2 (one-cycle delay, ZOH), already limited."""
        return self._u_hist[1] if self._reported else force_actual_N

    def _estimate(self, t, samples, force_actual_N):
        est = self.estimator
        if est is None:
            return
        reg = self.regressor
        reg.update(samples, self._applied_input(force_actual_N), t - self.dt, self.theta)
        est.update(reg)
        self.eps = est.eps
        self.adapting = est.adapting
        self.excitation = est.excitation
        self.weak_directions = est.weak_directions
        self.gamma_trace = est.trace()

    def _finish(self, out, u):
        self.z = list(out[1:1 + self.n])
        self.z1 = out[1]
        self.z2 = out[2] if self.n > 1 else 0.0
        if self._z3_buf is not None:
            self._z3_buf[self._recorder.slot] = out[3]
        self.u = u
        self.dc_hat = self.dc[1] if self.n > 1 else self.dc[0]
        self._u_hist[1], self._u_hist[0] = self._u_hist[0], u


class GeneralIARC(GeneralDIARC):
    """Indirect ARC (ref. [9]): the same law without the fast terms."""

    kind = "iarc"
    fast_adaptation = False


class GeneralDARC(GeneralDIARC):
    """Direct ARC: theta_hat' = sat(Proj(Gamma tau)), tau = -sum_i w_i z_i (through (5)).

    V = sum m_i z_i^2 / 2 + theta_tilde' Gamma^-1 theta_tilde / 2 and m_i z_i' containing
    w_i' theta_tilde give that tau; for the rigid motor w_2 = [x1d'' - k1 z1', x1d', Sf(x1d'), -1],
    the hand-written DARC's phi_c. No fast term (as control/darc.py).
    """

    kind = "darc"
    fast_adaptation = False

    def __init__(self, trajectory, period_s, cfg, command_limit, compiled, parameter_names,
                 gamma, theta0, lo, hi, rate_limit):
        super().__init__(trajectory, period_s, cfg, command_limit, compiled, None, parameter_names,
                         [0.0] * compiled.derivation.parsed.system.n,
                         [0.0] * compiled.derivation.parsed.system.n, 1.0)
        self.theta = list(theta0)
        self.lo, self.hi = list(lo), list(hi)
        self.gamma = gamma
        self.rate_limit = rate_limit
        self._law_w = compiled.step_law_w
        self.gamma_trace = sum(gamma[i][i] for i in range(len(gamma)))
        self.adapting = True
        self._tau = [0.0] * len(self.theta)        # scratch of direct_gain
        self._zeta = [0.0] * len(self.theta)

    def step(self, t, position_m, force_actual_N):
        args, _ = self._inputs(t, position_m, force_actual_N)
        out = self._law_w(*args)
        u = self.limit(out[0])
        g, tau, zeta = self.gamma, self._tau, self._zeta
        direct_gain(out, self.n, len(self.theta), g, tau, zeta)
        adapt_step(self.theta, zeta, g, self.lo, self.hi, self.rate_limit, self.dt)              # (5)
        self._finish(out, u)
        return u
