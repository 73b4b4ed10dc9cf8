#!/usr/bin/env python3
"""Theorem 2 on the sine session: the parameter error of DIARC and IARC against time, with the
exponential fitted to its decay (control/convergence.py), as docs/img/convergence-sine.png.

    .venv/bin/python tools/theorem2_figure.py [OUT.png]

Prints the fitted rates per parameter and of the error's norm, and the fit's residual.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from motor_twin.config import load_session  # noqa: E402
from motor_twin.runtime.session import run_session  # noqa: E402
from motor_twin.telemetry.plots import Figure, to_png  # noqa: E402

COLORS = {"diarc": (31, 119, 180), "iarc": (214, 39, 40)}


def main(out: str) -> None:
    s = load_session("configs/sine.yaml", [])
    lo, hi = s.controller.bounds.as_lists()
    width = np.array(hi) - np.array(lo)
    fig = Figure("sine session: parameter error / box width, and ln E = c - r t fitted to its envelope",
                 "log10 of the error's norm", width=620, height=280)
    for kind in ("diarc", "iarc"):
        result = run_session(s, kind)
        rec, rep = result.recorder, result.report
        t = np.asarray(rec.view("t_s"))
        err = np.linalg.norm((np.asarray(rec.theta()) - np.asarray(rec.theta_true())) / width, axis=1)
        conv = rep["convergence"]
        norm = conv["norm"]
        fig.add(t, np.log10(np.maximum(err, 1e-12)), COLORS[kind], label=f"{kind} error")
        span = (t >= norm["from_s"]) & (t <= norm["to_s"])
        line = (norm["ln_at_from"] - norm["rate_per_s"] * (t[span] - norm["from_s"])) / np.log(10.0)
        fig.add(t[span], line, (40, 40, 40), label=f"{kind} fit {norm['rate_per_s']:.2f}/s", dashed=True)
        rates = ", ".join(f"{n} {r:.2f}" for n, r in conv["rate_per_s"].items())
        print(f"{kind}: norm rate {norm['rate_per_s']:.3f} 1/s, residual {norm['residual']:.3f} "
              f"over {norm['from_s']:.2f}-{norm['to_s']:.2f} s; per parameter (1/s): {rates}; "
              f"PE {rep['excitation']['persistently_exciting']}, kappa_min "
              f"{rep['excitation']['kappa_min']:.2f} N^2 s; e_F {conv['z1_final_max_m'] * 1e6:.2f} um")
    to_png(fig, out)
    print(f"written {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/img/convergence-sine.png")
