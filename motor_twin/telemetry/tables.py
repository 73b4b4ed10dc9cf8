"""The metrics table of one or several runs, as rows of text: for the terminal, the Rerun
text views (Markdown) and the HTML report, so that all three show the same figures."""

from __future__ import annotations

import math
import textwrap

METRIC_COLUMNS = (("e_M um", "e_max_m", 1e6, "{:.2f}"), ("e_F um", "e_final_max_m", 1e6, "{:.2f}"),
                  ("e_rms um", "e_rms_m", 1e6, "{:.3f}"), ("u_rms N", "u_rms", 1.0, "{:.2f}"),
                  ("c_u", "c_u", 1.0, "{:.3f}"))


COMMAND_UNITS = {"force_N": "N", "voltage_V": "V"}

TERMINAL_COLUMNS = 100


def within_columns(text: str, indent: str = "  ") -> list[str]:
    """Each line of ``text`` wrapped at its spaces to fit a 100-column terminal, the
    continuations indented (a path or a token longer than that stays whole)."""
    out: list[str] = []
    for line in text.splitlines():
        out += textwrap.wrap(line, width=TERMINAL_COLUMNS, subsequent_indent=indent, break_long_words=False,
                             break_on_hyphens=False) or [line]
    return out


def parameter_names(reports) -> list[str]:
    names: list[str] = []
    for r in reports:
        for n in (r.get("parameters") or {}).get("names", []):
            if n not in names:
                names.append(n)
    return names


def metric_table(reports: list[dict], labels: list[str] | None = None) -> tuple[list[str], list[list[str]]]:
    """(header, rows): the run, the tracking indexes, then per parameter its final error
    in % of the truth ('-' where unknown: a real drive, or PID which estimates nothing)."""
    labels = labels or [r["controller"] for r in reports]
    names = parameter_names(reports)
    units = {COMMAND_UNITS.get(r.get("command", "force_N"), "") for r in reports}
    u_name = f"u_rms {units.pop()}" if len(units) == 1 else "u_rms"      # N, or V for a voltage command
    header = ["run", *[u_name if c[1] == "u_rms" else c[0] for c in METRIC_COLUMNS],
              *[f"{n} err %" for n in names]]
    rows = []
    for r, label in zip(reports, labels):
        m = r["metrics"]
        row = [label, *[fmt.format(m[key] * scale) for _, key, scale, fmt in METRIC_COLUMNS]]
        p = r.get("parameters") or {"names": [], "error_pct": []}
        err = dict(zip(p["names"], p["error_pct"]))
        row += [f"{err[n]:.2f}" if n in err and math.isfinite(err[n]) else "-" for n in names]
        rows.append(row)
    return header, rows


def markdown(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---:" if i else "---" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def fixed_width(header: list[str], rows: list[list[str]], max_width: int = 100) -> str:
    """Right-aligned columns (the first left-aligned), two spaces apart, or one where two
    would pass ``max_width`` (long run labels)."""
    widths = [max(len(x) for x in col) for col in zip(header, *rows)]
    gap = 2 if sum(widths) + 2 * (len(widths) - 1) <= max_width else 1

    def line(cells):
        return (" " * gap).join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    out = [line(header), "-" * (sum(widths) + gap * (len(widths) - 1))]
    return "\n".join([*out, *(line(r) for r in rows)])
