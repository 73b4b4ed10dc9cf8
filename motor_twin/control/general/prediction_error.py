"""The lines the generated estimator steps (gradient.py, rls.py) open with: the regressor's
entries each row can touch, read from ``v``, the prediction errors eps_r = F_r' theta - y_r
(Yao's DIARC paper, eq. (39)) and ||F||_F^2. Both steps must read the same entries in the
same order, so the floats the two estimators see are the same."""

from __future__ import annotations


def row_supports(entries) -> list[list[int]]:
    """The columns of F each row can make non-zero, from the layout ``entries`` ((row,
    column) of F, or (row, None) for y)."""
    nrows = 1 + max((r for r, _ in entries), default=-1)
    return [[c for r2, c in entries if r2 == r and c is not None] for r in range(nrows)]


def prediction_error_lines(entries) -> list[str]:
    """``f<r>_<j> = v[..]`` for every entry, then ``e<r>`` per row, then ``fro2``."""
    supports = row_supports(entries)
    rows = range(len(supports))
    where = {e: k for k, e in enumerate(entries)}
    lines = []
    for r in rows:
        lines += [f"    f{r}_{j} = v[{where[(r, j)]}]" for j in supports[r]]
    for r in rows:
        terms = " + ".join(f"f{r}_{j} * th[{j}]" for j in supports[r]) or "0.0"
        lines.append(f"    e{r} = {terms} - v[{where[(r, None)]}]")
    fro = " + ".join(f"f{r}_{j} * f{r}_{j}" for r in rows for j in supports[r]) or "0.0"
    lines.append(f"    fro2 = {fro}")
    return lines
