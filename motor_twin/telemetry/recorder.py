"""Preallocated per-cycle signal buffers, written by the control loop.

The loop only stores floats into arrays sized for the whole run (no allocation, no
logging); ``count`` tells readers (progress line, Rerun thread) how far it has got.
"""

from __future__ import annotations

import numpy as np

SCALARS = ("t_s", "position_m", "desired_m", "z1_m", "z2_m_s", "force_cmd_N", "force_applied_N",
           "dc_hat_N", "eps_N", "gamma_trace", "excitation", "adapting", "compute_us")


class Recorder:
    def __init__(self, cycles: int, parameter_names: tuple[str, ...]):
        self.cycles = cycles
        self.parameter_names = parameter_names
        self.count = 0
        self.data = {name: np.zeros(cycles) for name in SCALARS}
        p = len(parameter_names)
        self.theta = np.zeros((cycles, p))        # estimates
        self.theta_true = np.zeros((cycles, p))   # truth (twin only; NaN for a real drive)

    def store(self, k: int, t: float, ctrl, force_applied: float, compute_us: float, truth) -> None:
        d = self.data
        tr = ctrl.track
        d["t_s"][k] = t
        d["position_m"][k] = tr.x
        d["desired_m"][k] = tr.xd
        d["z1_m"][k] = ctrl.z1
        d["z2_m_s"][k] = ctrl.z2
        d["force_cmd_N"][k] = ctrl.u
        d["force_applied_N"][k] = force_applied
        d["dc_hat_N"][k] = ctrl.dc_hat
        d["eps_N"][k] = ctrl.eps
        d["gamma_trace"][k] = ctrl.gamma_trace
        d["excitation"][k] = ctrl.excitation
        d["adapting"][k] = ctrl.adapting
        d["compute_us"][k] = compute_us
        if ctrl.theta:
            self.theta[k] = ctrl.theta
            self.theta_true[k] = truth
        self.count = k + 1

    def view(self, name: str) -> np.ndarray:
        """The recorded part of one signal."""
        return self.data[name][: self.count]
