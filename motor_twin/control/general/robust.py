"""Robust gains and the guaranteed bound of Theorem 1 for a compiled design.

(22): on the operating range the lumped term of step i is bounded by h_i, and with a
constant k_is2, z_i [lumped - k_is2 z_i] <= h_i^2 / (4 k_is2) =: eps_ci (the attenuation
reported; as for the hand-written n = 2 law). h_i is bounded a priori from the
declaration: |w_i' theta_tilde| <= sum_j |w_ij| (theta_j,max - theta_j,min) (P1), plus
d_ciM (21), plus delta_i (Assumption 2), with w_i the derived regressor of theta_tilde,
evaluated along the desired trajectory (the operating range). Not counted: the
d alpha/d theta_hat theta_hat' terms (bounded by P3; small at the rates that occur) and the
desired-compensation difference phi(x) - phi(x_d), which is proportional to z and is left
to k_is1 -- so this is the continuous-time bound of the paper, checked on the twin.

(28)-(29) in force form: V = 1/2 sum c_i m_i z_i^2 with weights c_i > 0 (c = 1 is the
paper's V_n; a weight on the current channel lets the coupling b_2 z_2 z_3 be dominated
with realistic gains). Then V' <= -|z|' Q |z| + sum c_i eps_ci, with
Q_ii = c_i k_is1 and Q_i,i+1 = -(c_i b_i + c_{i+1} m_{i+1} gamma_di / b_i) / 2 (the M_s of (28)),
so V' <= -lambda_v V + eps_v with lambda_v = 2 lambda_min(D^-1/2 Q D^-1/2), D = diag(c_i m_i),
and V(t) <= exp(-lambda_v t) V(0) + eps_v / lambda_v (1 - exp(-lambda_v t))     (29).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Theorem1:
    h: list            # lumped-term bound per channel
    eps_c: list        # attenuation h^2 / (4 k_is2) per channel
    weights: list      # c_i
    inertia: list      # m_i used in V
    lambda_v: float    # 1/s; <= 0 means (28) does not hold for these gains
    eps_v: float

    def bound_V(self, t_s: float, v0: float) -> float:
        if self.lambda_v <= 0:
            return math.inf
        e = math.exp(-self.lambda_v * t_s)
        return e * v0 + self.eps_v / self.lambda_v * (1.0 - e)

    def V(self, z) -> float:
        return 0.5 * sum(c * m * zi * zi for c, m, zi in zip(self.weights, self.inertia, z))


def theorem1(compiled, theta_true, lo, hi, k_is1, k_is2, gamma_d, dc_max, delta, trajectory,
             duration_s, sample_s=1e-3) -> Theorem1:
    d = compiled.derivation
    ps = d.parsed
    n, p = ps.system.n, len(d.theta)
    width = [h - l for l, h in zip(lo, hi)]
    h = [0.0] * n
    steps = max(2, int(duration_s / sample_s))
    for s in range(steps):
        t = s * sample_s
        yd = list(trajectory.at(t))[: n + 1]
        xd = compiled.desired(*theta_true, *yd, t)
        w = compiled.weights(*xd, *theta_true, *yd, t)
        for i in range(n):
            acc = sum(abs(w[i * p + j]) * width[j] for j in range(p))
            h[i] = max(h[i], acc)
    h = [hi_ + dm + de for hi_, dm, de in zip(h, dc_max, delta)]
    eps_c = []
    for i in range(n):
        if h[i] > 0 and k_is2[i] <= 0:
            eps_c.append(math.inf)
        else:
            eps_c.append(h[i] * h[i] / (4.0 * k_is2[i]) if h[i] > 0 else 0.0)
    subs = dict(zip(d.theta, theta_true))
    subs.update(ps.constants)
    m = [float(ch.inertia.subs(subs)) for ch in ps.channels]
    b = [float(ch.gain.subs(subs)) for ch in ps.channels]
    best = None
    for logr in np.linspace(-4, 4, 161):          # weight of the last channel
        c = [1.0] * n
        if n >= 3:
            c[-1] = 10.0 ** logr
        q = np.diag([c[i] * k_is1[i] for i in range(n)])
        for i in range(n - 1):
            off = -0.5 * (c[i] * b[i] + c[i + 1] * m[i + 1] * gamma_d[i] / b[i])
            q[i, i + 1] = q[i + 1, i] = off
        dm = np.diag([1.0 / math.sqrt(c[i] * m[i]) for i in range(n)])
        lam = 2.0 * float(np.linalg.eigvalsh(dm @ q @ dm).min())
        eps_v = sum(ci * e for ci, e in zip(c, eps_c))
        if best is None or lam > best.lambda_v:
            best = Theorem1(h, eps_c, c, m, lam, eps_v)
        if n < 3:
            break
    return best
