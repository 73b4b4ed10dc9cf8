"""Rerun view of a twin drive served alone (``motor-twin drive --rerun ...``).

No controller runs here, so there is no per-cycle recorder: a background thread samples
the twin node every ``interval_s`` of wall time (20 Hz by default) and logs its motor
state -- position, velocity, applied force, true parameters -- and, as text events, NMT
and CiA 402 state changes and faults with their EMCY codes. The node's SYNC path is
never touched; reading a few floats from another thread is all this costs it.
"""

from __future__ import annotations

import threading
import time

import rerun as rr

from motor_twin.config import PARAMETER_NAMES
from motor_twin.telemetry import schema

LABEL = "drive"


class DriveMonitor:
    def __init__(self, telemetry, twin, interval_s: float = 0.05):
        self.tel = telemetry
        self.twin = twin
        self.interval_s = interval_s
        self.samples = 0
        self._stop = threading.Event()
        self._thread = None
        self._last_state = None
        self._faults_seen = 0
        self._t0 = time.monotonic()
        p = f"/{LABEL}"
        rec = telemetry.rec
        rec.log(f"{p}/tracking/position_m", rr.SeriesLines(names=["position"]), static=True)
        rec.log(f"{p}/force_N", rr.SeriesLines(names=["applied"]), static=True)
        rec.log(f"{p}/velocity_m_s", rr.SeriesLines(names=["velocity"]), static=True)

    def __enter__(self):
        if self.tel.enabled:
            self._thread = threading.Thread(target=self._run, name="rerun-drive", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._sample()          # the final state, faults included

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self._sample()
            except Exception as exc:    # a viewer problem must never stop the drive
                self.tel.warn(f"Rerun monitoring of the drive stopped: {exc}")
                return

    def _sample(self) -> None:
        twin, rec, p = self.twin, self.tel.rec, f"/{LABEL}"
        plant = twin.plant
        rec.set_time(schema.TIMELINE, duration=time.monotonic() - self._t0)
        rec.log(f"{p}/tracking/position_m", rr.Scalars(plant.position_m))
        rec.log(f"{p}/velocity_m_s", rr.Scalars(plant.velocity_m_s))
        rec.log(f"{p}/force_N", rr.Scalars(plant.applied_force_N))
        for name, value in zip(PARAMETER_NAMES, twin.true_parameters()):
            rec.log(f"{p}/{schema.truth_path(name)}", rr.Scalars(value))
        stats = twin.stats()
        state = (stats["nmt"], stats["state"])
        if state != self._last_state:
            rec.log(f"{p}/{schema.EVENTS}", rr.TextLog(f"NMT {state[0]}, CiA 402 {state[1]}", level="INFO"))
            self._last_state = state
        for fault in stats["faults"][self._faults_seen:]:
            rec.log(f"{p}/{schema.EVENTS}",
                    rr.TextLog(f"fault at {fault['t_s']:.4f} s: EMCY {fault['emcy']} {fault['text']}",
                               level="ERROR"))
        self._faults_seen = len(stats["faults"])
        self.samples += 1
