"""The normalized gradient step (39), (41) written out for the declared parameters and rows.

The same layout as rls.py: ``v`` holds the regressor's filtered entries (``entries``: (row,
column) of F, or (row, None) for y), so the step reads only the columns a row can touch. The
text goes into a ``DesignSource`` (codegen.py): the scalar estimator runs it exec'd and numba
compiles the same module for the batch side. Generated function:

    gen_gradient_gain(g, v, theta, nu) -> (eps rows, ||F||_F^2, Gamma tau)
        eps_r = F_r' theta - y_r (39); tau = -sum_r F_r eps_r / (1 + nu ||F||_F^2) (41)

The order of the operations is that of the loops over F the step replaces (row by row, each
product F_ri eps_r scaled, then Gamma tau over every column), so the floats are the same.
"""

from __future__ import annotations

from motor_twin.control.general.codegen import DesignSource
from motor_twin.control.general.prediction_error import prediction_error_lines, row_supports

NAME = "gen_gradient_gain"


def gradient_source(p: int, entries) -> DesignSource:
    supports = row_supports(entries)
    rows = range(len(supports))
    lines = [f"def {NAME}(g, v, th, nu):"]
    lines += prediction_error_lines(entries)
    lines.append("    scale = 1.0 / (1.0 + nu * fro2)")
    for i in range(p):
        terms = [f"f{r}_{i} * e{r} * scale" for r in rows if i in supports[r]]
        lines.append(f"    tau{i} = {' - '.join(['-' + terms[0], *terms[1:]]) if terms else '0.0'}")
    zeta = [" + ".join(f"g[{i}][{j}] * tau{j}" for j in range(p)) or "0.0" for i in range(p)]
    lines.append(f"    return [{', '.join(f'e{r}' for r in rows)}], fro2, [{', '.join(zeta)}]")
    source = DesignSource()
    source.add_text(NAME, "\n".join(lines) + "\n")
    return source
