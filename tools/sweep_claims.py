#!/usr/bin/env python3
"""How robust is the paper's comparison? DIARC / IARC / DARC over a set of variations.

    .venv/bin/python tools/sweep_claims.py

Each row varies one thing from the default session; each cell is
e_rms um / e_F um / worst final error of mass, viscous, Coulomb in %.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from motor_twin.config import load_session  # noqa: E402
from motor_twin.control.tuning import gain_warning  # noqa: E402
from motor_twin.runtime.session import run_session  # noqa: E402

CASES = {
    "default": [],
    "initial estimates at the low bounds": ["controller.initial={mass: 1.3, viscous: 5.5, coulomb: 2.6, offset: -40}"],
    "initial estimates at the high bounds": ["controller.initial={mass: 4.2, viscous: 17, coulomb: 9.9, offset: 40}"],
    "true mass 4.0 kg": ["motor.mass=4.0"],
    "true mass 1.5 kg": ["motor.mass=1.5"],
    "faster moves (2 m/s, 30 m/s^2)": ["trajectory.v_max=2", "trajectory.a_max=30", "trajectory.j_max=3000"],
    "ripple + 15 N step (configs/disturbed)": ["motor.ripple.amplitude=2.5",
                                                "motor.disturbances=[{kind: step, at_s: 4.3, value: 15}]"],
    "random 3 N rms, 20 Hz": ["motor.disturbances=[{kind: random, amplitude: 3, bandwidth_hz: 20}]"],
    "ripple + 10 N sine at 2 Hz": ["motor.ripple.amplitude=2.5",
                                   "motor.disturbances=[{kind: sine, amplitude: 10, frequency_hz: 2}]"],
    # friction the controllers do not model (their smooth Coulomb x Sf stays as it is)
    "stiction 9 N, Stribeck 10 mm/s (configs/stiction)": ["motor.friction_model=stiction",
                                                           "motor.static_friction=9",
                                                           "motor.stribeck_velocity=0.01"],
    "stiction 9 N, Stribeck 50 mm/s": ["motor.friction_model=stiction", "motor.static_friction=9",
                                       "motor.stribeck_velocity=0.05"],
}
KINDS = ("diarc", "iarc", "darc")


def main() -> int:
    print(f"{'case':<50} " + " ".join(f"{k:>20}" for k in KINDS) + "   best e_rms")
    for name, overrides in CASES.items():
        s = load_session(None, overrides)
        reports = {k: run_session(s, k).report for k in KINDS}
        cells = []
        for k in KINDS:
            m, p = reports[k]["metrics"], reports[k]["parameters"]
            cells.append(f"{m['e_rms_m'] * 1e6:6.2f}/{m['e_final_max_m'] * 1e6:5.2f}/{max(p['error_pct'][:3]):5.1f}")
        best = min(KINDS, key=lambda k: reports[k]["metrics"]["e_rms_m"])
        flag = "  (gain warning)" if gain_warning(s) else ""
        print(f"{name:<50} " + " ".join(f"{c:>20}" for c in cells) + f"   {best}{flag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
