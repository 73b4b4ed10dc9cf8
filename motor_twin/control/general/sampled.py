"""The estimator's rows on the sampled data, built symbolically and compiled once.

The discrete relations (the weights, the Hermite quadrature of a sampled state inside a
row; derivation and figures in estimator.py) are written here as sympy expressions of the
raw samples, substituted into the derived rows F, y of (32)-(33) and compiled by the same
``lambdify`` as the law. At run time one straight-line call per sample gives every
non-zero entry of F and y at t_{k-1}: no per-state lists, no second evaluation for the
second weight, no separate calls for the one-sided rates (CSE shares their terms).

Arguments of the compiled function, in this order:
    for each sampled state j (encoder, reported):  s_j(t_k), s_j(t_{k-1}), s_j(t_{k-2})
    theta_hat (the quadrature's rates), u over [t_{k-2}, t_{k-1}), u over [t_{k-1}, t_k), t_{k-1}
Outputs: the entries listed in ``SampledRows.entries`` ((row, column), column None = y),
then the gate state's mean value (1 without a gate).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from motor_twin.control.general.derive import lambdify

_HALF = sp.Rational(1, 2)


@dataclass
class SampledRows:
    fn: object              # compiled: see the module docstring
    sampled: list           # indices of the sampled states, in argument order
    entries: list           # (row, column or None for y) of each output but the last
    hat_row: list           # True where the row uses the hat weight (differenced channel)


def sampled_rows(compiled, period_s: float) -> SampledRows:
    d = compiled.derivation
    ps = d.parsed
    n = ps.system.n
    sensors = [c.sensor for c in ps.system.channels]
    ts = sp.Symbol("Ts_s", positive=True)
    t1 = sp.Symbol("t_k1", real=True)                        # t_{k-1}, where the rows sit
    u_left = sp.Symbol("u_left", real=True)                  # held over [t_{k-2}, t_{k-1})
    u_right = sp.Symbol("u_right", real=True)                # held over [t_{k-1}, t_k)
    sampled = [j for j in range(n) if sensors[j] != "difference"]
    raw = {j: [sp.Symbol(f"{d.x[j].name}_{lag}", real=True) for lag in ("k", "k1", "k2")]
           for j in sampled}

    uniform, hat, der, nodes = {}, {}, {}, {}
    for j in range(n):
        if sensors[j] == "difference":                       # velocity from positions
            s0, s1, s2 = raw[j - 1]
            v = (s0 - s2) / (2 * ts)                         # exact mean of v, both weights
            acc = (s0 - 2 * s1 + s2) / ts ** 2               # exact hat mean of v'
            uniform[j] = hat[j] = v
            der[j] = acc
            nodes[j] = (v - ts * acc, v, v + ts * acc)       # inside the Ts^2 correction only
        else:
            s0, s1, s2 = raw[j]
            uniform[j] = (s2 + 2 * s1 + s0) / 4              # trapezoids, corrected below
            hat[j] = sp.Rational(7, 10) * s1 + sp.Rational(3, 20) * (s0 + s2)
            der[j] = (s0 - s2) / (2 * ts)                    # exact mean of s'
            nodes[j] = (s2, s1, s0)
    used = set().union(*(e.free_symbols for e in (*(f for r in d.residual_F for f in r), *d.residual_y)))
    at = [{d.x[j]: nodes[j][m] for j in range(n)} for m in range(3)]    # t_{k-2}, t_{k-1}, t_k
    for j in sampled:
        if d.x[j] not in used:
            continue
        rate = d.rates[j]
        left0 = rate.xreplace({**at[0], ps.u: u_left, ps.t: t1 - ts})   # s'(t_{k-2}+)
        left1 = rate.xreplace({**at[1], ps.u: u_left, ps.t: t1})        # s'(t_{k-1}-)
        right0 = rate.xreplace({**at[1], ps.u: u_right, ps.t: t1})      # s'(t_{k-1}+)
        right1 = rate.xreplace({**at[2], ps.u: u_right, ps.t: t1 + ts})  # s'(t_k-)
        uniform[j] += ts / 24 * (left0 - left1 + right0 - right1)
        hat[j] += ts * ((left0 - right1) / 30 + (right0 - left1) / 20)

    xdot = [sp.Symbol(f"dot_{s.name}", real=True) for s in d.x]        # as in derive()
    outputs, entries, hat_row = [], [], []
    for r, i in enumerate(d.rows):
        mean = hat if sensors[i] == "difference" else uniform
        hat_row.append(sensors[i] == "difference")
        sub = {d.x[j]: mean[j] for j in range(n)}
        sub.update({xdot[j]: der[j] for j in range(n)})
        sub.update({ps.u: _HALF * (u_left + u_right), ps.t: t1})        # held inputs: exact mean
        for col, f in enumerate(d.residual_F[r]):
            if f != 0:
                outputs.append(f.xreplace(sub))
                entries.append((r, col))
        outputs.append(d.residual_y[r].xreplace(sub))
        entries.append((r, None))
    gate = ps.system.gate_state
    outputs.append(uniform[gate - 1] if gate else sp.Integer(1))

    ns = {s.name: v for s, v in ps.constants.items()}
    ns["Ts_s"] = float(period_s)
    args = [*(s for j in sampled for s in raw[j]), *d.theta, u_left, u_right, t1]
    return SampledRows(lambdify(args, outputs, ns), sampled, entries, hat_row)
