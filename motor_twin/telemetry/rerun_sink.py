"""Rerun output: one recording stream per command, one background streamer per run.

The control loop never calls Rerun (``rr.log`` costs 30-100 us, a 2 kHz cycle is 500 us).
It writes the recorder's preallocated buffers; a :class:`RerunStreamer` thread wakes every
~100 cycles of session time, takes the newly recorded slice as zero-copy numpy views and
hands it to ``send_columns`` (one call per entity, all signals of an entity in one
multi-series Scalars column, so the two time columns are stored once per entity).

A viewer that is absent or goes away never stops a session: a ``connect`` target is
probed before it is added as a sink (an unreachable gRPC sink makes ``set_sinks`` block
~5 s and ``flush`` fail after ~6 s), the final flush is bounded and caught, and each
problem is reported once as one ``motor-twin: warning:`` line. Files are written by their
own sink, so they stay complete whatever the viewer does.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import sys
import threading
import time
import uuid
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

import rerun as rr  # after motor_twin.telemetry has set RUST_LOG (see its __init__)

from motor_twin.config import PARAMETER_NAMES, Bounds, RerunMode
from motor_twin.output_paths import output_path_problem
from motor_twin.telemetry import schema
from motor_twin.telemetry.blueprint import default_blueprint

# Each batch holds the GIL for a few ms inside Rerun/Arrow, whatever its size: measured at
# 2 kHz realtime over 10 s, batches of 100 cycles made ~900 cycles >100 us late, batches of
# 0.5 s ~150 (telemetry off: ~90). The live view still scrolls twice a second.
BATCH_S = 0.5
FLUSH_TIMEOUT_S = 3.0        # bound on waiting for a slow or vanished viewer at the end
PROBE_TIMEOUT_S = 1.0        # TCP probe of a connect target before it becomes a sink
SPAWN_PORT = 9876


class TelemetryError(Exception):
    """A telemetry setting the user must fix (e.g. the directory of save=PATH is missing)."""


def warn(message: str) -> None:
    print(f"motor-twin: warning: {message}", file=sys.stderr, flush=True)


def _probe(url: str, timeout_s: float = PROBE_TIMEOUT_S) -> str | None:
    """None when something listens at the URL's host:port, else why not (one phrase)."""
    parsed = urlparse(url.replace("rerun+", "", 1).replace("rerun://", "http://", 1))
    host = parsed.hostname or "127.0.0.1"
    port = parsed.port or (443 if parsed.scheme == "https" else 9876)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
        return None
    except OSError as exc:
        return exc.strerror or type(exc).__name__


def _rerun_executable() -> str | None:
    # The viewer binary ships in the wheel, next to this interpreter; PATH may not have it.
    candidate = Path(sys.executable).parent / "rerun"
    return str(candidate) if candidate.exists() else None


def _exception_line(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _unit_of(name: str) -> str:
    fields = {f.name: f for f in dataclasses.fields(Bounds)}
    return fields[name].metadata.get("unit", "") if name in fields else ""


class RerunTelemetry:
    """The recording stream of one command (``run``, ``compare``, ``drive``) and its sinks.

    ``labels``: the runs that will stream into it (one entity tree each, for the blueprint).
    """

    def __init__(self, modes: tuple[RerunMode, ...], labels=("diarc",), parameter_names=PARAMETER_NAMES,
                 *, warn=warn, flush_timeout_s: float = FLUSH_TIMEOUT_S):
        self.warn = warn
        self.flush_timeout_s = flush_timeout_s
        self.files = [m.target for m in modes if m.kind == "save"]
        for path in self.files:
            problem = output_path_problem(path)
            if problem:
                raise TelemetryError(f"telemetry.rerun: save={path}: {problem}")
        self.viewers: list[str] = []
        self.labels = [schema.entity_label(x) for x in labels]
        self.rec = rr.RecordingStream(schema.APPLICATION_ID, recording_id=uuid.uuid4())
        sinks = [rr.FileSink(path) for path in self.files]
        for m in modes:
            if m.kind == "connect":
                url = m.target
            elif m.kind == "spawn":
                url = self._spawn()
            else:
                continue
            if url is None:
                continue
            reason = _probe(url)
            if reason is not None:
                self.warn(f"no Rerun viewer at {url} ({reason}); the session runs without it"
                          + self._file_note())
                continue
            sinks.append(rr.GrpcSink(url))
            self.viewers.append(url)
        self.enabled = bool(sinks)
        if self.enabled:
            self.rec.set_sinks(*sinks, default_blueprint=default_blueprint(self.labels, parameter_names))
            self.rec.send_recording_name("motor_twin " + " vs ".join(self.labels))
        self._closed = False

    def _file_note(self) -> str:
        return f"; data still saved to {', '.join(self.files)}" if self.files else ""

    def _spawn(self) -> str | None:
        if sys.platform.startswith("linux") and not any(
                os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
            self.warn("no display for the Rerun viewer (DISPLAY / WAYLAND_DISPLAY not set); the session "
                      "runs without it; use --rerun save=PATH and open the file where there is a screen"
                      + self._file_note())
            return None
        try:
            # recording=: without it rr.spawn looks for a global recording, finds none and
            # silently starts nothing ("Rerun is disabled - spawn() call ignored")
            rr.spawn(port=SPAWN_PORT, connect=False, executable_path=_rerun_executable(),
                     recording=self.rec)
        except Exception as exc:  # no display, no binary, ...: the session must still run
            self.warn(f"could not start the Rerun viewer ({exc}); the session runs without it"
                      + self._file_note())
            return None
        return f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"

    def streamer(self, **kwargs) -> RerunStreamer:
        return RerunStreamer(self, **kwargs)

    def close(self) -> None:
        """Flush (bounded) and close every sink. Never raises: a session's data is in the
        recorder and its files whatever the viewer did."""
        if self._closed or not self.enabled:
            self._closed = True
            return
        self._closed = True
        try:
            self.rec.flush(timeout_sec=self.flush_timeout_s)
        except Exception:
            who = ", ".join(self.viewers) if self.viewers else "a sink"
            self.warn(f"the Rerun viewer at {who} did not take all data within "
                      f"{self.flush_timeout_s:g} s (closed?)" + self._file_note())
        try:
            self.rec.disconnect()   # closes the files (writes their footer)
        except Exception as exc:
            self.warn(f"closing the Rerun sinks failed: {exc}")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RerunStreamer:
    """Session observer: streams one run's recorder into a :class:`RerunTelemetry`.

    ``start`` (before the first cycle) logs the static metadata and warms Rerun up (its
    first calls take ~200 ms); the thread then sends every ``batch_s`` of session time (or
    ``min_batch_cycles``) or more
    recorded cycles; ``stop`` sends the rest and the end-of-session summary, which the
    reader uses to tell a complete recording from a truncated one.
    """

    def __init__(self, telemetry: RerunTelemetry, *, batch_s: float = BATCH_S,
                 min_batch_cycles: int | None = None, label: str | None = None):
        self.tel = telemetry
        self.rec = telemetry.rec
        self.batch_s = batch_s
        self.min_batch = min_batch_cycles          # None: batch_s of session time, set at start
        self.label = label
        self.sent = 0                 # cycles sent so far
        self.batches = 0
        self.send_s_max = 0.0         # longest single batch send (wall), for the benchmark
        self.error: Exception | None = None
        self._events_sent = 0
        self._report = None
        self._stop = threading.Event()
        self._thread = None
        self._recorder = None

    # ---------------------------------------------------------------- observer protocol

    def start(self, recorder, info) -> None:
        if not self.tel.enabled:
            return
        self._recorder = recorder
        self._trajectory = info["trajectory"]
        session = info["session"]
        self.prefix = "/" + schema.entity_label(self.label or info["label"])
        self._period_s = session.period_s
        self._session = session
        lo, hi = session.controller.bounds.as_lists()
        names = list(recorder.parameter_names)
        index = {n: i for i, n in enumerate(PARAMETER_NAMES)}
        self._bounds = [(lo[index[n]], hi[index[n]]) if n in index else (math.nan, math.nan) for n in names]
        meta = {
            "format": schema.FORMAT, "version": schema.FORMAT_VERSION,
            "label": self.prefix[1:], "controller": info["controller"],
            "run_order": self.tel.labels.index(self.prefix[1:]) if self.prefix[1:] in self.tel.labels
            else len(self.tel.labels),
            "rate_hz": session.rate_hz, "period_s": session.period_s,
            "cycles_planned": recorder.cycles,
            "parameters": [{"name": n, "unit": _unit_of(n), "lo": b[0], "hi": b[1]}
                           for n, b in zip(names, self._bounds)],
            "extra_channels": list(recorder.channels),
            "config": dataclasses.asdict(session),
        }
        rec, p = self.rec, self.prefix
        rec.log(f"{p}/{schema.SESSION_DOC}",
                rr.TextDocument(json.dumps(meta, indent=1)), static=True)
        for d in (*schema.DENSE, schema.COV_EIG):
            rec.log(f"{p}/{d.path}", rr.SeriesLines(names=[f"{p[1:]} {n}" for n in d.names]), static=True)
        for n in names:
            unit = f" [{_unit_of(n)}]" if _unit_of(n) else ""
            rec.log(f"{p}/{schema.estimate_path(n)}", rr.SeriesLines(names=f"{p[1:]} {n}{unit}"), static=True)
            rec.log(f"{p}/{schema.truth_path(n)}", rr.SeriesLines(names=f"true {n}", colors=[160, 160, 160]),
                    static=True)
            rec.log(f"{p}/{schema.bounds_path(n)}", rr.SeriesLines(names=[f"{n} min", f"{n} max"],
                                                                      colors=[[200, 60, 60], [200, 60, 60]]),
                    static=True)
        self._warm_up()
        if self.min_batch is None:
            self.min_batch = max(1, round(self.batch_s * session.rate_hz))
        self._poll_s = min(0.1, max(0.02, self.min_batch * session.period_s / 2))
        self._thread = threading.Thread(target=self._run, name=f"rerun-{p[1:]}", daemon=True)
        self._thread.start()

    def finish(self, report: dict) -> None:
        self._report = report

    def stop(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        self._thread = None
        self._send_available(final=True)
        if self._report is not None:
            self._send_excitation()
        count = self._recorder.count
        # e_F's window depends on how many cycles ran: known only now
        # stop() runs in the session's finally: an exception on its way out is what ended it
        ended_by = sys.exc_info()[1]
        ended = self._report.get("ended", "completed") if self._report is not None else None
        summary = {"cycles": count, "completed": ended == "completed", "ended": ended,
                   "ended_by": None if ended_by is None else _exception_line(ended_by),
                   "last_cycle_start_s": self._trajectory.last_cycle_start(count * self._period_s),
                   "wall_s": self._report["wall_s"] if self._report else None,
                   "drive": self._report.get("drive") if self._report else None}
        try:
            self.rec.log(f"{self.prefix}/{schema.SUMMARY_DOC}",
                         rr.TextDocument(json.dumps(summary, indent=1)), static=True)
        except Exception as exc:
            self._fail(exc)

    def _send_excitation(self) -> None:
        """Eq. (47) per window, at each window's end (after the run: windows need all of it)."""
        r = self._recorder
        if r.count < 3 or not r.fits_whole():     # windows over a day's run: not held (recorder.py)
            return
        try:
            from motor_twin.control.excitation import scalar_excitation_series

            series = scalar_excitation_series(self._session, self._trajectory, r.view("position_m"),
                                              r.view("force_applied_N"))
            for kind, (stops, lam, cond) in series.items():
                if not len(stops):
                    continue
                index = [rr.TimeColumn(schema.TIMELINE, duration=stops * self._period_s),
                         rr.TimeColumn(schema.CYCLE, sequence=stops)]
                for what, values in (("lambda_min", lam), ("cond", cond)):
                    self.rec.send_columns(f"{self.prefix}/{schema.excitation_path(kind, what)}", index,
                                          rr.Scalars.columns(scalars=values))
        except Exception as exc:
            self._fail(exc)

    # ---------------------------------------------------------------- the thread

    def _warm_up(self) -> None:
        # Build (and drop) columns of the same types the thread will send, so the first
        # real batch does not pay Rerun's and Arrow's one-time set-up inside the session.
        z = np.zeros((2, 2))
        rr.TimeColumn(schema.TIMELINE, duration=z[:, 0])
        rr.TimeColumn(schema.CYCLE, sequence=np.zeros(2, dtype=np.int64))
        rr.Scalars.columns(scalars=z)
        rr.Scalars.columns(scalars=z[:, 0])
        rr.TextLog.columns(text=["warm-up"], level=["INFO"])

    def _run(self) -> None:
        while not self._stop.wait(self._poll_s):
            self._send_available(final=False)

    def _send_available(self, final: bool) -> None:
        if self.error is not None:
            return
        count = self._recorder.count
        if count - self.sent < (1 if final else self.min_batch):
            if final:
                self._send_events()
            return
        t0 = time.perf_counter()
        try:
            self._send(self.sent, count)
        except Exception as exc:
            self._fail(exc)
            return
        self.sent = count
        self.batches += 1
        self.send_s_max = max(self.send_s_max, time.perf_counter() - t0)

    def _fail(self, exc: Exception) -> None:
        if self.error is None:
            self.error = exc
            self.tel.warn(f"Rerun streaming of {self.prefix[1:]} stopped: {exc}" + self.tel._file_note())

    def _send(self, start: int, stop: int) -> None:
        r, rec, p = self._recorder, self.rec, self.prefix
        cycles = np.arange(start, stop, dtype=np.int64)
        index = [rr.TimeColumn(schema.TIMELINE, duration=r.view("t_s", start, stop)),
                 rr.TimeColumn(schema.CYCLE, sequence=cycles)]
        for d in schema.DENSE:
            if len(d.signals) == 1:
                values = r.view(d.signals[0], start, stop)
            else:
                values = np.stack([r.view(s, start, stop) for s in d.signals], axis=1)
            if d.scale != 1.0:
                values = values * d.scale
            rec.send_columns(f"{p}/{d.path}", index, rr.Scalars.columns(scalars=values), strict=True)
        for name, buf in r.channels.items():
            rec.send_columns(f"{p}/{schema.EXTRA_PREFIX}{name}", index,
                             rr.Scalars.columns(scalars=r.view(name, start, stop)), strict=True)
        if r.parameter_names:
            self._send_estimates(start, stop, index)
        cov_cycles, gamma = r.covariance(start, stop)
        if len(cov_cycles):        # eigenvalues here, in the thread: never in the loop
            eig = np.linalg.eigvalsh(gamma)
            rec.send_columns(f"{p}/{schema.COV_EIG.path}",
                             [rr.TimeColumn(schema.TIMELINE, duration=r.view("t_s", start, stop)[cov_cycles - start]),
                              rr.TimeColumn(schema.CYCLE, sequence=cov_cycles)],
                             rr.Scalars.columns(scalars=np.stack([eig[:, 0], eig[:, -1]], axis=1)), strict=True)
        self._send_events()

    def _send_estimates(self, start: int, stop: int, index) -> None:
        r, rec, p = self._recorder, self.rec, self.prefix
        theta = r.theta(start, stop)
        truth = r.theta_true(start, stop)
        t = r.view("t_s", start, stop)
        # Truth and bounds are piecewise constant: log them at the ends of the batch and
        # around every change only (a payload change steps the true mass), not per cycle.
        ends = np.array([0, len(t) - 1])
        for i, name in enumerate(r.parameter_names):
            rec.send_columns(f"{p}/{schema.estimate_path(name)}", index,
                             rr.Scalars.columns(scalars=theta[:, i]), strict=True)
            col = truth[:, i]
            if np.isfinite(col).any():
                change = np.flatnonzero(col[1:] != col[:-1]) + 1
                rows = np.unique(np.concatenate([ends, change - 1, change]))
                rec.send_columns(f"{p}/{schema.truth_path(name)}", self._sparse_index(t, start, rows),
                                 rr.Scalars.columns(scalars=col[rows]), strict=True)
            lo, hi = self._bounds[i]
            rec.send_columns(f"{p}/{schema.bounds_path(name)}", self._sparse_index(t, start, ends),
                             rr.Scalars.columns(scalars=np.array([[lo, hi], [lo, hi]])), strict=True)

    @staticmethod
    def _sparse_index(t, start, rows):
        return [rr.TimeColumn(schema.TIMELINE, duration=t[rows]),
                rr.TimeColumn(schema.CYCLE, sequence=start + rows.astype(np.int64))]

    def _send_events(self) -> None:
        events = self._recorder.events_since(self._events_sent)
        if not events:
            return
        self._events_sent += len(events)
        cycles = np.array([k for k, _, _ in events], dtype=np.int64)
        self.rec.send_columns(
            f"{self.prefix}/{schema.EVENTS}",
            [rr.TimeColumn(schema.TIMELINE, duration=cycles * self._period_s),
             rr.TimeColumn(schema.CYCLE, sequence=cycles)],
            rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]), strict=True)
