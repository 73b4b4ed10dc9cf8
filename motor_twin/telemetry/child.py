"""Telemetry out of the control process: a child process owns the Rerun recording stream.

In the control process the loop stores into the recorder as always, but the recorder's
buffers are shared memory (``recorder.shared_memory_recorders``), and nothing else runs
there: no encoding, no sending, no Rerun at all. The child attaches to the buffers and
runs the same :class:`~motor_twin.telemetry.rerun_sink.RerunStreamer` as the in-process
path, reading rows as they complete (``t_s`` written last, see the recorder), so the
recording is the same. Rare messages go over a pipe: start (the buffers' names, the
session), events (drive state, faults, EMCY), the report, stop, close.

A child that dies is one warning line; the run goes on without Rerun (its files then end
where the child did, and say so when read back: no end-of-session record).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time

import numpy as np

from motor_twin.config import PARAMETER_NAMES, RerunMode
from motor_twin.telemetry.recorder import (COV_EVERY, ChunkReader, RecorderError, _segment_class,
                                           shared_memory_recorders)

START_TIMEOUT_S = 60.0       # the child imports Rerun and opens its sinks: seconds on a slow host
STOP_TIMEOUT_S = 60.0        # the final batch of a long run, then the summary
CLOSE_TIMEOUT_S = 30.0
CHILD_NICE = 10
STORE_WAIT_S = 30.0         # a chunk on its way to the store: the writer is behind a busy disk


def _warn(message: str) -> None:
    print(f"motor-twin: warning: {message}", file=sys.stderr, flush=True)


class TelemetryProcess:
    """Parent side: the same interface as ``RerunTelemetry`` for the commands (``streamer``,
    ``close``, ``files``, ``viewers``, ``enabled``). While it is open, recorders are created
    in shared memory."""

    def __init__(self, modes: tuple[RerunMode, ...], labels=("diarc",), parameter_names=PARAMETER_NAMES,
                 *, warn=_warn, start_timeout_s: float = START_TIMEOUT_S):
        from motor_twin.telemetry.rerun_sink import checked_files

        self.warn = warn
        self.files = checked_files(modes)
        self.dead = False
        self.closed = False
        self._lock = threading.Lock()
        ctx = mp.get_context("spawn")        # a fresh interpreter: no copy of the parent's threads
        self._conn, child_conn = ctx.Pipe()
        self.process = ctx.Process(target=child_main, args=(child_conn, tuple(modes), list(labels),
                                                            tuple(parameter_names)),
                                   name="motor-twin-telemetry", daemon=True)
        self.process.start()
        child_conn.close()
        reply = self._call(None, "ready", start_timeout_s)
        self.enabled = bool(reply and reply[1])
        self.viewers = list(reply[2]) if reply else []
        self._shared = shared_memory_recorders()
        self._entered = not self.dead
        if self._entered:
            self._shared.__enter__()

    # ------------------------------------------------------------------ the pipe

    def _died(self, why: str) -> None:
        if not self.dead:
            self.dead = True
            code = self.process.exitcode
            note = (f"; {', '.join(self.files)} ends where it stopped" if self.files else "")
            self.warn(f"the telemetry process {why}" + (f" (exit code {code})" if code is not None else "")
                      + f"; the session runs on without Rerun{note}")

    def send(self, message) -> None:
        if self.dead:
            return
        try:
            with self._lock:
                self._conn.send(message)
        except (OSError, EOFError, ValueError):
            self._died("died")

    def _call(self, message, expect: str, timeout_s: float):
        """Send (unless None) and wait for the reply named ``expect``; None if the child is gone."""
        if message is not None:
            self.send(message)
        if self.dead:
            return None
        try:
            if not self._conn.poll(timeout_s):
                self._died(f"did not answer within {timeout_s:g} s")
                return None
            reply = self._conn.recv()
        except (OSError, EOFError):
            self._died("died")
            return None
        if reply[0] != expect:
            self._died(f"failed: {reply[1] if len(reply) > 1 else reply[0]}")
            return None
        return reply

    # ------------------------------------------------------------------ the commands' side

    def streamer(self, label: str | None = None, **_) -> "ProcessStreamer":
        return ProcessStreamer(self, label)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._entered:
            self._entered = False
            self._shared.__exit__(None, None, None)
        self._call(("close",), "closed", CLOSE_TIMEOUT_S)
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ProcessStreamer:
    """Session observer in the control process: hands the shared buffers to the child."""

    def __init__(self, tel: TelemetryProcess, label: str | None):
        self.tel = tel
        self.label = label
        self._recorder = None
        self.stats: dict = {}

    def start(self, recorder, info) -> None:
        if self.tel.dead or not self.tel.enabled:
            recorder.unlink_shared()
            return
        if not recorder.segments:
            raise RuntimeError("the recorder is not in shared memory: create the session inside the "
                               "TelemetryProcess (it turns shared_memory_recorders on)")
        self._recorder = recorder
        with recorder._events_lock:            # events so far (the drive's enable), then each as it comes
            before = list(recorder.events)
            recorder.on_event = lambda row, level, text: self.tel.send(("event", row, level, text))
        self.tel._call(("start", self.label, recorder.shared_spec(), info["session"], info["controller"],
                        info["label"], before), "started", START_TIMEOUT_S)
        recorder.unlink_shared()      # both processes have them mapped: no name left behind
        if self.tel.dead:
            recorder.on_event = None

    def finish(self, report: dict) -> None:
        if self._recorder is not None:
            self.tel.send(("finish", report))

    def stop(self) -> None:
        if self._recorder is None:
            return
        self._recorder.on_event = None
        from motor_twin.telemetry.rerun_sink import _exception_line

        ended_by = sys.exc_info()[1]
        reply = self.tel._call(("stop", self._recorder.count, None if ended_by is None else _exception_line(ended_by)),
                               "stopped", STOP_TIMEOUT_S)
        self.stats = reply[1] if reply else {}
        self._recorder = None


# ---------------------------------------------------------------------- the child

class SharedRecorderView(ChunkReader):
    """The recorder's read side, over the shared buffers: what RerunStreamer reads. Rows of
    the current chunk come from the buffers, older ones from the recorder's store files."""

    def __init__(self, spec: dict, events):
        self.cycles = spec["cycles"]
        self.chunk = spec["chunk"]
        self._store_dir = spec["store_dir"]
        self.parameter_names = tuple(spec["parameter_names"])
        self._cov_pairs = [tuple(p) for p in spec["cov_pairs"]]
        n_cov = (self.chunk + COV_EVERY - 1) // COV_EVERY if self._cov_pairs else 0
        segment = _segment_class()        # attached, never closed by the collector (see the recorder)
        self._segments = {k: segment(name=name) for k, name in spec["segments"].items()}
        size = {k: (n_cov if k.startswith("cov") else 2 if k == "header" else self.chunk) for k in self._segments}
        self._arrays = {k: np.frombuffer(shm.buf, dtype=np.float64, count=size[k])
                        for k, shm in self._segments.items()}
        self._header = self._arrays.pop("header")
        self.channels = {name: self._arrays[f"ch:{name}"] for name in spec["channels"]}
        for k in list(self._arrays):      # the store's names (see Recorder._columns)
            if k.startswith("ch:"):
                self._arrays[k[3:]] = self._arrays.pop(k)
            elif k.startswith("cov"):
                r, c = self._cov_pairs[int(k[3:])]
                self._arrays[f"cov{r}_{c}"] = self._arrays.pop(k)
        self._t = self._arrays["t_s"]
        self._count = 0
        self.final_count = None
        self.events = list(events)
        self._lock = threading.Lock()

    @property
    def count(self) -> int:
        """Rows complete so far: those whose t_s (stored last) is a number."""
        if self.final_count is not None:
            return self.final_count
        base = self._memory_base()
        if base < 0:                       # the loop is starting the next chunk
            return self._count
        j = max(self._count - base, 0)
        while j < self.chunk:
            nan = np.flatnonzero(np.isnan(self._t[j:j + 65536]))
            if len(nan):
                j += int(nan[0])
                break
            j = min(self.chunk, j + 65536)
        if self._memory_base() == base:    # not reused meanwhile: the count holds
            self._count = max(self._count, base + j)
        return self._count

    def add_event(self, row: int, level: str, text: str) -> None:
        with self._lock:
            self.events.append((row, level, text))

    def events_since(self, index: int):
        with self._lock:
            return self.events[index:]

    # the ChunkReader hooks
    def _memory_base(self) -> int:
        return int(self._header[0])

    def _column(self, name: str):
        return self._arrays[name]

    def _stored(self, name: str, index: int, pos: int, end: int, per: int) -> np.ndarray:
        """A chunk that has left the buffers: from the store's file once the recorder's
        writer has it there (a chunk waits in the control process for milliseconds)."""
        deadline = time.monotonic() + STORE_WAIT_S
        while int(self._header[1]) <= index:
            if self._header[1] < 0 or time.monotonic() > deadline:
                raise RecorderError(f"cycles {pos * per}-{end * per - 1} never reached the run's store "
                                    f"({self._store_dir})")
            time.sleep(0.005)
        return np.fromfile(os.path.join(self._store_dir, name + ".f64"), dtype=np.float64,
                           count=end - pos, offset=8 * pos)


def child_main(conn, modes, labels, parameter_names) -> None:
    """The child: one RerunTelemetry, one RerunStreamer per run, driven by the pipe."""
    try:        # below the control loop: where the two want the same CPU, the loop wins
        os.nice(CHILD_NICE)
    except (AttributeError, OSError):
        pass
    try:
        from motor_twin.control.trajectory import default_trajectory
        from motor_twin.telemetry.rerun_sink import RerunTelemetry

        tel = RerunTelemetry(modes, labels, parameter_names)
    except Exception as exc:            # reported by the parent as one line
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", tel.enabled, tel.viewers))
    streamer = view = None
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):      # the control process is gone: close the files
            break
        kind = message[0]
        try:
            if kind == "start":
                _, label, spec, session, controller, info_label, events = message
                view = SharedRecorderView(spec, events)
                streamer = tel.streamer(label=label)
                streamer.start(view, {"controller": controller, "session": session, "label": info_label,
                                      "trajectory": default_trajectory(session)})
                conn.send(("started",))
            elif kind == "event" and view is not None:
                view.add_event(*message[1:])
            elif kind == "finish" and streamer is not None:
                streamer.finish(message[1])
            elif kind == "stop" and streamer is not None:
                view.final_count = message[1]
                streamer.stop(ended_by=message[2])
                conn.send(("stopped", {"batches": streamer.batches, "send_s_max": streamer.send_s_max}))
            elif kind == "close":
                break
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            break
    tel.close()
    try:
        conn.send(("closed",))
    except (OSError, EOFError):
        pass
