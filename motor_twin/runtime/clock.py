"""The two clocks of a session: the same loop, the same frames, different waiting.

``LockstepClock``: virtual time, no waiting at all; the cycle index is the time.
``RealtimeClock``: absolute deadlines t0 + k*Ts on the monotonic clock (no drift from
accumulating sleeps). ``method="hybrid"`` sleeps until a margin before the deadline and
spins for the rest (the spin overshoots by well under 1 us). The margin follows the OS:
after every ``window`` cycles it becomes the 99.9th percentile of how late that window's
sleeps woke, plus a guard, never below ``spin_s`` and otherwise never above
``max_spin_fraction`` of the period (on these VMs the sleep's tail swings between ~150
and ~450 us from one minute to the next: a fixed 150 us margin left 2.7-4.5 % of 2 kHz
cycles over 100 us late in a noisy phase). ``method="sleep"`` is the plain
``time.sleep`` loop it is compared with. A cycle whose deadline has passed by half a
period or more is skipped and counted, not run in a burst to catch up (a virtual machine
freezes its vCPU for ms now and then), whether it was late before the wait or woke that late from it: the loop runs
the cycle whose deadline is nearest, at that deadline (see ``_catch_up``). Lateness of
every cycle that runs is stored in a preallocated buffer: the loop allocates nothing per
cycle (the quantile, once per window, is the exception).
"""

from __future__ import annotations

import math
import time
from array import array

import numpy as np


class LockstepClock:
    kind = "lockstep"

    def start(self, period_s: float, cycles: int) -> None:
        pass

    def wait(self, k: int) -> int:
        return k

    def stats(self) -> dict:
        return {}


class RealtimeClock:
    kind = "realtime"

    def __init__(self, method: str = "hybrid", spin_s: float = 150e-6, *, window: int = 1024,
                 quantile: float = 0.999, guard_s: float = 50e-6, max_spin_fraction: float = 0.6,
                 now=time.perf_counter, sleep=time.sleep):
        if method not in ("hybrid", "sleep"):
            raise ValueError(f"unknown realtime wait method {method!r}")
        self.method = method
        self.min_spin_s = self.spin_s = spin_s if method == "hybrid" else 0.0
        self.max_spin_fraction = max_spin_fraction
        self.quantile = quantile
        self.guard_s = guard_s
        self.window = window
        self._oversleep = array("d", bytes(8 * window))      # how late each sleep of this window woke
        self._sleeps = self._window_cycles = 0
        self._now = now
        self._sleep = sleep
        self.missed = 0
        self.count = 0
        self._late = array("d")
        self._missed_buf = None
        self._rec = None
        self._late_max, self._late_over = 0.0, 0

    def attach_recorder(self, recorder) -> None:
        """Lateness (us) and the running count of missed cycles become the recorder's
        channels ``lateness_us`` / ``missed_cycles`` (row i = the i-th cycle run), so
        telemetry shows them live. Call before ``start``; without it the clock keeps its
        own buffer."""
        self._late = recorder.add_channel("lateness_us")
        self._missed_buf = recorder.add_channel("missed_cycles")
        self._rec = recorder

    def start(self, period_s: float, cycles: int) -> None:
        self.period_s = period_s
        if self._missed_buf is None:
            self._late = array("d", bytes(8 * max(cycles, 1)))
        self.count = 0
        self.missed = 0
        self._late_max, self._late_over = float("-inf"), 0
        self.spin_s, self._sleeps, self._window_cycles = self.min_spin_s, 0, 0
        self._t0 = self._now() + period_s          # first deadline one period from now

    def wait(self, k: int) -> int:
        """Wait for cycle k's deadline; return the cycle to run (> k when cycles were missed)."""
        now = self._now
        deadline = self._t0 + k * self.period_s
        t = now()
        k, deadline = self._catch_up(k, deadline, t)
        remaining = deadline - t - self.spin_s
        if remaining > 0:
            self._sleep(remaining)
            if self.spin_s:
                self._oversleep[self._sleeps] = now() - t - remaining
                self._sleeps += 1
        if self.spin_s:
            while now() < deadline:
                pass
        t = now()
        if t - deadline >= 0.5 * self.period_s:
            # the OS stalled us in the sleep itself: this cycle's time has gone (run under its
            # own time, over the bus, a cycle 4 ms late read 4 mm of false error at speed)
            k, deadline = self._catch_up(k, deadline, t)
            while t < deadline:
                t = now()
        i = self.count
        rec = self._rec
        if rec is not None and i - rec.base < len(self._late):
            j = i - rec.base             # the recorder's row of this cycle (it streams in chunks)
            late = self._late[j] = (t - deadline) * 1e6
            self._missed_buf[j] = self.missed
            self.count = i + 1
            if late > self._late_max:    # whole-run figures without holding the whole run
                self._late_max = late
            if late > 100.0:
                self._late_over += 1
        elif i < len(self._late):
            self._late[i] = (t - deadline) * 1e6
            self.count = i + 1
        if self.spin_s:
            self._window_cycles += 1
            if self._window_cycles == self.window:
                self._adapt_margin()      # after the deadline: its cost is the cycle's, not lateness
        return k

    def _catch_up(self, k: int, deadline: float, t: float) -> tuple[int, float]:
        """The cycle to run at time ``t``: k itself while it is less than half a period late,
        else the cycle whose deadline is nearest (the ones before it skipped, counted). Half
        a period, as the drive counts: a realtime twin moves the motor by the whole periods
        nearest to a SYNC's arrival, so a SYNC sent later than that is taken for the next
        cycle's (a one-period jump of the axis against the controller's time: v * Ts, 0.5 mm
        at 1 m/s and 2 kHz)."""
        late = t - deadline
        if late < 0.5 * self.period_s:
            return k, deadline
        skip = int(late / self.period_s + 0.5)
        self.missed += skip
        return k + skip, deadline + skip * self.period_s

    def _adapt_margin(self) -> None:
        """At the end of each window of cycles: spin for as long as the OS lately overslept
        (a high quantile, plus a guard). A window with almost no sleeps (the margin, or the
        cycle's own work, took the whole wait) has nothing to learn from: the margin halves,
        so a margin raised in a noisy minute does not hold the core for good."""
        n = self._sleeps
        if n >= max(8, self.window // 32):
            i = min(n - 1, math.ceil(self.quantile * (n - 1)))
            late = float(np.partition(np.frombuffer(self._oversleep, dtype=np.float64)[:n], i)[i])
            margin = late + self.guard_s
        else:
            margin = 0.5 * self.spin_s
        cap = max(self.min_spin_s, self.max_spin_fraction * self.period_s)   # the minimum wins
        self.spin_s = min(cap, max(self.min_spin_s, margin))
        self._sleeps = self._window_cycles = 0

    def lateness_s(self) -> np.ndarray:
        if self._rec is not None:
            return self._rec.view("lateness_us", 0, self.count) * 1e-6
        return np.frombuffer(self._late, dtype=np.float64)[:self.count] * 1e-6

    def stats(self) -> dict:
        if not self.count:
            return {"method": self.method, "cycles": 0, "missed": self.missed}
        out = {"method": self.method, "cycles": self.count, "missed": self.missed, "spin_us": self.spin_s * 1e6}
        if self._rec is not None and not self._rec.fits_whole():
            # a day-long run: the percentiles from the recorder's store, chunk by chunk
            from motor_twin.telemetry.metrics import recorded_percentiles

            p50, p99 = recorded_percentiles(self._rec, "lateness_us", (50, 99), self.count)
            return {**out, "late_p50_us": p50, "late_p99_us": p99, "late_max_us": self._late_max,
                    "late_over_100us": self._late_over}
        late_us = self.lateness_s() * 1e6
        return {**out, "late_p50_us": float(np.percentile(late_us, 50)),
                "late_p99_us": float(np.percentile(late_us, 99)),
                "late_max_us": float(late_us.max()),
                "late_over_100us": int((late_us > 100.0).sum())}


def make_clock(kind: str, method: str = "hybrid"):
    return LockstepClock() if kind == "lockstep" else RealtimeClock(method)
