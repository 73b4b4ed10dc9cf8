"""The least-squares step (42)-(43) written out for the declared parameters and rows.

GeneralLeastSquares (estimator.py) runs the same arithmetic for any p; as loops over
nested lists it cost 10-16 us per sample in CPython, most of the derived step. The
supports of the rows (which columns of F can be non-zero) are known from the derivation,
so the products can be written out once, like the hand-written p = 4 step in
control/estimator.py. The text goes into a ``DesignSource`` (codegen.py): the scalar
estimator runs it exec'd, and numba compiles the same module for the batch side
(batch/derived.py), so both evaluate the same operations. ``g`` is Gamma as nested lists
or a 2-D array, ``v`` and ``theta`` lists or 1-D arrays: the text only indexes them.
Generated functions:

    gen_rls_gain(g, v, theta, dt) -> (eps rows, ||F||_F^2, norm, Gamma tau, q)
        v: the regressor's filtered entries (GeneralRegressor.values, laid out as
        ``entries``: (row, column) of F, or (row, None) for y)
        eps_r = F_r' theta - y_r (39); q_r = Gamma F_r; norm = 1 + dt sum_r F_r' q_r;
        Gamma tau = -sum_r q_r eps_r / norm (43)
    gen_rls_covariance(g, q, k, grow) -> None, in place:
        Gamma <- grow (Gamma - k sum_r q_r q_r'),   k = dt / norm            (42)
    gen_rls_trace(g) -> tr(Gamma)

``blocks``: the rows touch disjoint columns, so a diagonal Gamma stays block diagonal under
(42) and only the blocks are written (off-block entries stay exactly zero).
"""

from __future__ import annotations

from motor_twin.control.general.codegen import DesignSource
from motor_twin.control.general.prediction_error import prediction_error_lines, row_supports

NAMES = ("gen_rls_gain", "gen_rls_covariance", "gen_rls_trace")


def compile_rls(p: int, entries, blocks: bool):
    """(gain, covariance, trace, source): the three functions exec'd from ``rls_source``."""
    source = rls_source(p, entries, blocks)
    namespace = source.load()
    return (*(namespace[name] for name in NAMES), source)


def rls_source(p: int, entries, blocks: bool) -> DesignSource:
    """The least-squares step for ``p`` parameters and the regressor layout ``entries``."""
    supports = row_supports(entries)
    rows = range(len(supports))
    outer = [list(sup) if blocks else list(range(p)) for sup in supports]   # where q_r lives
    need = sorted({i for o in outer for i in o} | {j for s in supports for j in s})
    lines = ["def gen_rls_gain(g, v, th, dt):"]
    lines += [f"    g{i} = g[{i}]" for i in need]
    lines += prediction_error_lines(entries)
    for r in rows:
        for i in outer[r]:
            terms = " + ".join(f"g{i}[{j}] * f{r}_{j}" for j in supports[r]) or "0.0"
            lines.append(f"    q{r}_{i} = {terms}")
    tr = " + ".join(f"f{r}_{i} * q{r}_{i}" for r in rows for i in supports[r]) or "0.0"
    lines.append(f"    norm = 1.0 + dt * ({tr})")
    lines += [f"    s{r} = -e{r} / norm" for r in rows]
    zeta = []
    for i in range(p):
        terms = " + ".join(f"q{r}_{i} * s{r}" for r in rows if i in outer[r])
        zeta.append(terms or "0.0")
    q_all = [f"q{r}_{i}" for r in rows for i in outer[r]]
    lines.append(f"    return [{', '.join(f'e{r}' for r in rows)}], fro2, norm, "
                 f"[{', '.join(zeta)}], ({', '.join(q_all)}{',' if len(q_all) == 1 else ''})")

    source = DesignSource()
    source.add_text(NAMES[0], "\n".join(lines) + "\n")
    lines = ["def gen_rls_covariance(g, q, k, grow):"]
    if q_all:
        lines.append(f"    {', '.join(q_all)}{',' if len(q_all) == 1 else ''} = q")
    pairs = sorted({(i, j) for o in outer for i in o for j in o if i <= j}) if blocks else \
        [(i, j) for i in range(p) for j in range(i, p)]
    lines += [f"    g{i} = g[{i}]" for i in sorted({i for pr in pairs for i in pr})]
    for i, j in pairs:
        terms = [f"q{r}_{i} * q{r}_{j}" for r in rows if i in outer[r] and j in outer[r]]
        if len(terms) == 1:              # (k q_i) q_j: the hand-written p = 4 order of operations
            new = f"grow * (g{i}[{j}] - k * {terms[0]})"
        elif terms:
            new = f"grow * (g{i}[{j}] - k * ({' + '.join(terms)}))"
        else:
            new = f"grow * g{i}[{j}]"
        lines.append(f"    g{i}[{j}] = {new}" if i == j else f"    g{i}[{j}] = g{j}[{i}] = {new}")
    lines.append("    return None")
    source.add_text(NAMES[1], "\n".join(lines) + "\n")
    lines = ["def gen_rls_trace(g):"]
    lines.append(f"    return {' + '.join(f'g[{i}][{i}]' for i in range(p)) or '0.0'}")
    source.add_text(NAMES[2], "\n".join(lines) + "\n")
    return source
