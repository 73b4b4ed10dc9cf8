"""Preallocated per-cycle signal buffers, written by the control loop.

The loop only stores floats into buffers sized for the whole run (no allocation, no
logging); ``count`` tells readers (the progress line, the Rerun thread) how far it has
got. Buffers are ``array('d')`` -- item assignment is about twice as fast as into a numpy
array -- and readers get zero-copy numpy views of them.

Shared memory (while :func:`shared_memory_recorders` is on, i.e. while a telemetry child
process owns the Rerun stream): every buffer is a ``multiprocessing.shared_memory``
segment seen through a ``memoryview`` cast to doubles (item assignment as fast as into an
array). ``t_s`` starts as NaN and :meth:`store` writes it last, so a reader in another
process knows row k is complete once ``t_s[k]`` is a number: the loop publishes nothing
more than the values it stores anyway.
"""

from __future__ import annotations

import threading
from array import array

import numpy as np

SCALARS = ("t_s", "position_m", "desired_m", "z1_m", "z2_m_s", "force_cmd_N", "force_applied_N",
           "dc_hat_N", "eps_N", "gamma_trace", "excitation", "adapting", "compute_us")


COV_EVERY = 8   # covariance sampled every 8th cycle (4 ms at 2 kHz): enough to plot, ~0.1 us/cycle

_SHARED = [0]   # > 0: new recorders allocate shared memory (see shared_memory_recorders)


class shared_memory_recorders:
    """Context (re-entrant): recorders created inside it keep their buffers in shared memory."""

    def __enter__(self):
        _SHARED[0] += 1
        return self

    def __exit__(self, *exc):
        _SHARED[0] -= 1


def _segment_class():
    """SharedMemory that does not try to close itself when collected: its buffer stays
    exported to the recorder's memoryviews (and numpy views of them) for the recorder's
    life; the mapping goes with the process."""
    from multiprocessing import shared_memory

    class Segment(shared_memory.SharedMemory):
        def __del__(self):
            pass

    return Segment


def _local(n: int):
    return array("d", bytes(8 * n))


class Recorder:
    def __init__(self, cycles: int, parameter_names: tuple[str, ...], covariance=None):
        """``covariance``: the estimator's Gamma (p x p list of lists, updated in place), or
        None. Its upper triangle is sampled every COV_EVERY cycles so that a reader can
        compute eigenvalues off the loop; the loop itself computes none."""
        self.cycles = cycles
        self.parameter_names = tuple(parameter_names)
        self.count = 0
        self.segments: dict[str, object] = {}      # buffer key -> SharedMemory (shared mode only)
        self._alloc = self._shared if _SHARED[0] > 0 else (lambda key, n: _local(n))
        self._buf = {name: self._alloc(name, cycles) for name in SCALARS}
        p = len(self.parameter_names)
        self._theta = [self._alloc(f"theta{i}", cycles) for i in range(p)]
        self._truth = [self._alloc(f"truth{i}", cycles) for i in range(p)]
        b = self._buf
        self._t, self._x, self._xd, self._z1, self._z2 = (b["t_s"], b["position_m"], b["desired_m"],
                                                          b["z1_m"], b["z2_m_s"])
        self._u, self._fa, self._dc, self._eps = (b["force_cmd_N"], b["force_applied_N"],
                                                  b["dc_hat_N"], b["eps_N"])
        self._gt, self._exc, self._ad, self._cu = (b["gamma_trace"], b["excitation"],
                                                   b["adapting"], b["compute_us"])
        self._cov = covariance
        p_cov = len(covariance) if covariance is not None else 0
        self._cov_pairs = [(i, j) for i in range(p_cov) for j in range(i, p_cov)]
        n_cov = (cycles + COV_EVERY - 1) // COV_EVERY if p_cov else 0
        self._cov_buf = [self._alloc(f"cov{i}", n_cov) for i in range(len(self._cov_pairs))]
        if self.segments:
            np.frombuffer(self._t, dtype=np.float64)[:] = np.nan      # "row not stored yet"
        self.on_event = None     # callable(row, level, text), e.g. forwarding to a telemetry child
        self.channels: dict[str, array] = {}     # extra scalar channels, see add_channel
        self.events: list[tuple[int, str, str]] = []   # (cycle, level, text), see event
        self._events_lock = threading.Lock()

    def add_channel(self, name: str) -> array:
        """A preallocated per-cycle buffer for a signal this module does not know (bus load,
        lateness, ...): the owner writes ``buf[k]`` during cycle k, before ``store(k)``.
        ``name`` carries its unit (``bus_load_pct``, ``lateness_us``). Register before the loop."""
        if name in self._buf or name in self.channels:
            raise ValueError(f"recorder channel {name!r} exists already")
        buf = self.channels[name] = self._alloc(f"ch:{name}", self.cycles)
        return buf

    def _shared(self, key: str, n: int):
        shm = _segment_class()(create=True, size=max(8, 8 * n))
        self.segments[key] = shm
        return shm.buf.cast("d")[:n] if n else shm.buf.cast("d")[:0]

    def shared_spec(self) -> dict:
        """What a reader in another process needs to attach: sizes, names, segment names."""
        if not self.segments:
            raise ValueError("this recorder is not in shared memory (create it inside shared_memory_recorders())")
        return {"cycles": self.cycles, "parameter_names": self.parameter_names, "cov_pairs": self._cov_pairs,
                "channels": list(self.channels), "segments": {k: shm.name for k, shm in self.segments.items()}}

    def unlink_shared(self) -> None:
        """Remove the segments' names (once the reader attached): the memory lives on in both
        processes while mapped, and nothing is left in /dev/shm whatever happens next."""
        for shm in self.segments.values():
            try:
                shm.unlink()
            except FileNotFoundError:
                pass

    def event(self, level: str, text: str) -> None:
        """A rare text event (drive state change, fault, EMCY) stamped with the current cycle.

        Allocates (a tuple): for events, never for per-cycle data. ``level`` is a Rerun
        TextLog level: TRACE, DEBUG, INFO, WARN, ERROR, CRITICAL."""
        with self._events_lock:
            self.events.append((self.count, level, text))
            if self.on_event is not None:
                self.on_event(self.count, level, text)

    def events_since(self, index: int) -> list[tuple[int, str, str]]:
        with self._events_lock:
            return self.events[index:]

    def store(self, k: int, t: float, ctrl, force_applied: float, compute_us: float, truth) -> None:
        tr = ctrl.track
        self._x[k] = tr.x
        self._xd[k] = tr.xd
        self._z1[k] = ctrl.z1
        self._z2[k] = ctrl.z2
        self._u[k] = ctrl.u
        self._fa[k] = force_applied
        self._dc[k] = ctrl.dc_hat
        self._eps[k] = ctrl.eps
        self._gt[k] = ctrl.gamma_trace
        self._exc[k] = ctrl.excitation
        self._ad[k] = ctrl.adapting
        self._cu[k] = compute_us
        th = ctrl.theta
        for i, buf in enumerate(self._theta):
            buf[k] = th[i]
            self._truth[i][k] = truth[i]
        if self._cov is not None and k % COV_EVERY == 0:
            g, j = self._cov, k // COV_EVERY
            for buf, (r, c) in zip(self._cov_buf, self._cov_pairs):
                buf[j] = g[r][c]
        self._t[k] = t           # last: in shared memory, a number here says "row k is complete"
        self.count = k + 1

    def covariance(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(cycles, Gamma samples of shape (m, p, p)) for the sampled cycles in [start, stop)."""
        stop = self.count if stop is None else stop
        if self._cov is None:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 0, 0))
        j0, j1 = -(-start // COV_EVERY), -(-stop // COV_EVERY)
        p = len(self._cov)
        out = np.empty((j1 - j0, p, p))
        for buf, (r, c) in zip(self._cov_buf, self._cov_pairs):
            out[:, r, c] = out[:, c, r] = np.frombuffer(buf, dtype=np.float64)[j0:j1]
        return np.arange(j0, j1, dtype=np.int64) * COV_EVERY, out

    def view(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Zero-copy numpy view of one signal (or extra channel) over [start, stop)
        (default: all recorded)."""
        stop = self.count if stop is None else stop
        buf = self._buf[name] if name in self._buf else self.channels[name]
        return np.frombuffer(buf, dtype=np.float64)[start:stop]

    def theta(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Parameter estimates, shape (cycles, p)."""
        stop = self.count if stop is None else stop
        return np.stack([np.frombuffer(b, dtype=np.float64)[start:stop] for b in self._theta], axis=1) \
            if self._theta else np.zeros((stop - start, 0))

    def theta_true(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """True parameters (twin only; NaN for a real drive), shape (cycles, p)."""
        stop = self.count if stop is None else stop
        return np.stack([np.frombuffer(b, dtype=np.float64)[start:stop] for b in self._truth], axis=1) \
            if self._truth else np.zeros((stop - start, 0))
