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

from motor_twin.config import PARAMETER_NAMES, Bounds, RerunMode, session_to_data
from motor_twin.telemetry.output_paths import OutputUnwritable, disk_reason, output_path_problem, probe_output
from motor_twin.telemetry import schema
from motor_twin.telemetry.blueprint import default_blueprint, z1_range_um
from motor_twin.telemetry.metrics import parameter_errors, recorded_marks, recorded_tracking_metrics
from motor_twin.telemetry.session_text import session_markdown
from motor_twin.telemetry.tables import markdown, metric_table

# Each batch holds the GIL for a few ms inside Rerun/Arrow, whatever its size: measured at
# 2 kHz realtime over 10 s, batches of 100 cycles made ~900 cycles >100 us late, batches of
# 0.5 s ~150 (telemetry off: ~90). The live view still scrolls twice a second.
BATCH_S = 0.5
# A file sink keeps a few hundred bytes per chunk it wrote until the file's footer (measured
# with rerun-sdk 0.41, 26 entities at 2 kHz: 0.5 s batches grew the process by ~2.2 MB per
# minute of session, 16 s batches by ~0.1): files take their batches this much less often.
FILE_BATCH_S = 10.0
FLUSH_TIMEOUT_S = 3.0        # bound on waiting for a slow or vanished viewer at the end
PROBE_TIMEOUT_S = 1.0        # TCP probe of a connect target before it becomes a sink
SPAWN_PORT = 9876
LIVE_RATE_HZ = 200.0         # samples per second of session time sent to a live viewer (files: every cycle)
LIVE_FLUSH_TIMEOUT_S = 1.0
FILE_FLUSH_TIMEOUT_S = 60.0  # a file batch is written in ms; only a disk that hangs takes this
ERROR_EVERY = 8              # estimate errors in % (display only): every 8th cycle, 4 ms at 2 kHz


class TelemetryError(Exception):
    """A telemetry setting the user must fix (e.g. the directory of save=PATH is missing)."""


def checked_files(modes) -> list[str]:
    """The ``save=`` targets of the modes, each one a file that can be written (else one line:
    a bad path is TelemetryError, a full or read-only file system OutputUnwritable)."""
    files = [m.target for m in modes if m.kind == "save"]
    for path in files:
        problem = output_path_problem(path)
        if problem:
            raise TelemetryError(f"telemetry.rerun: save={path}: {problem}")
    for path in files:
        probe_output(path, f"telemetry.rerun: save={path}")
    return files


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


class _Fanout:
    """The used recording streams as one: what is logged through it reaches each of them
    (static styles, text, events, marks); the streamer sends the per-cycle columns to each
    stream itself, at the stream's own rate."""

    def __init__(self, streams):
        self.streams = streams

    def log(self, *args, **kwargs):
        for rec in self.streams:
            rec.log(*args, **kwargs)

    def send_columns(self, *args, **kwargs):
        for rec in self.streams:
            rec.send_columns(*args, **kwargs)

    def send_blueprint(self, *args, **kwargs):
        for rec in self.streams:
            rec.send_blueprint(*args, **kwargs)

    def set_time(self, *args, **kwargs):
        for rec in self.streams:
            rec.set_time(*args, **kwargs)

    def flush(self, timeout_sec: float):
        """Every stream (files first), then the first failure, if any."""
        failure = None
        for rec in self.streams:
            try:
                rec.flush(timeout_sec=timeout_sec)
            except Exception as exc:
                failure = failure or exc
        if failure is not None:
            raise failure

    def disconnect(self):
        for rec in self.streams:
            rec.disconnect()


class RerunTelemetry:
    """The recording stream of one command (``run``, ``compare``, ``drive``) and its sinks.

    ``labels``: the runs that will stream into it (one entity tree each, for the blueprint).
    """

    def __init__(self, modes: tuple[RerunMode, ...], labels=("diarc",), parameter_names=PARAMETER_NAMES,
                 *, warn=warn, flush_timeout_s: float = FLUSH_TIMEOUT_S, layout=None):
        self.warn = warn
        self.flush_timeout_s = flush_timeout_s
        self.files = checked_files(modes)
        self.viewers: list[str] = []
        self.labels = [schema.entity_path(x) for x in labels]
        # the blueprint, given the z1 axis ranges known at the end (None while running);
        # a multi-axis run brings its own (telemetry/axes_view.py)
        self._layout = layout or (lambda z1_ranges=None: default_blueprint(self.labels, parameter_names,
                                                                           z1_ranges=z1_ranges))
        rates = [float(m.target) for m in modes if m.kind == "live-rate"]
        self.live_rate_hz = rates[-1] if rates else LIVE_RATE_HZ
        # Two streams of one recording: the files get every cycle, a live viewer every
        # stride-th (live_rate_hz of session time), so that it keeps up with a lockstep run.
        recording_id = uuid.uuid4()
        self._file_rec = rr.RecordingStream(schema.APPLICATION_ID, recording_id=recording_id)
        self._live_rec = rr.RecordingStream(schema.APPLICATION_ID, recording_id=recording_id)
        self.rec = self._live_rec          # for rr.spawn below; the fan-out of the used streams after
        file_sinks = [rr.FileSink(path) for path in self.files]
        live_sinks = []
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
            live_sinks.append(rr.GrpcSink(url))
            self.viewers.append(url)
        self.targets: list[tuple[object, bool]] = []     # (stream, live?)
        blueprint = self._layout()
        for rec, sinks, live in ((self._file_rec, file_sinks, False), (self._live_rec, live_sinks, True)):
            if sinks:
                try:
                    rec.set_sinks(*sinks, default_blueprint=blueprint)
                except RuntimeError as exc:
                    if live:
                        raise
                    # the file system filled after the probe: Rerun writes the start of the
                    # recording here and says only "Failed to write: <why>"
                    why = str(exc).rpartition("Failed to write: ")[2] or str(exc)
                    raise OutputUnwritable(f"telemetry.rerun: save={', '.join(self.files)}: cannot write "
                                           f"there ({why}); nothing was run") from None
                rec.send_recording_name("motor_twin " + " vs ".join(self.labels))
                self.targets.append((rec, live))
        self.enabled = bool(self.targets)
        self.rec = _Fanout([rec for rec, _ in self.targets])
        self.parameter_names = tuple(parameter_names)
        self._closed = False
        self._file_trouble_told = False
        self._results: list[tuple[str, dict, bool]] = []
        self._streamers: list[RerunStreamer] = []

    def _file_note(self) -> str:
        return f"; data still saved to {', '.join(self.files)}" if self.files else ""

    def file_trouble(self, exc: Exception) -> bool:
        """Whether ``exc`` is a recording file's: its file system is full or read-only (Rerun's
        file sink stops without saying why). Then one warning naming the file, once."""
        troubled = [(path, why) for path in self.files if (why := disk_reason(path))]
        if not troubled:
            return False
        if not self._file_trouble_told:
            self._file_trouble_told = True
            self.warn("the Rerun recording " + ", ".join(f"{path} ({why})" for path, why in troubled)
                      + f" stopped taking data ({exc}): the file is cut short; the session runs on")
        return True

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

    def add_result(self, label: str, report: dict, completed: bool = True) -> None:
        """One run's row in the results table (a Markdown text view at /results, logged again
        with every run, so a ``compare`` recording ends with all of them)."""
        self._results.append((label, report, completed))
        header, rows = metric_table([r for _, r, _ in self._results], [x for x, _, _ in self._results])
        notes = [f"- {x}: ended early; figures up to where it ended" for x, _, ok in self._results if not ok]
        text = "\n".join(["## Results", "", markdown(header, rows), "",
                           "e_M = max |z1|, e_F = max |z1| over the last motion cycle, e_rms = rms z1, "
                           "c_u = rms(du) / rms(u); parameter errors in % of the truth at the end.", *notes])
        self.rec.log(f"/{schema.RESULTS_DOC}", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def _send_final_blueprint(self) -> None:
        """The layout again, now with each z1 axis fitted to its run's e_M (see z1_range_um)."""
        ranges = {label: z1_range_um(r["metrics"]["e_max_m"] * 1e6) for label, r, _ in self._results}
        try:
            self.rec.send_blueprint(self._layout(z1_ranges=ranges))
        except Exception as exc:
            self.warn(f"could not send the final Rerun layout: {exc}")

    def streamer(self, **kwargs) -> RerunStreamer:
        streamer = RerunStreamer(self, **kwargs)
        self._streamers.append(streamer)
        return streamer

    def live_lost(self, exc: Exception) -> None:
        """The live viewer stopped taking data: one warning, and the stream is dropped (the
        files keep every cycle)."""
        if not any(live for _, live in self.targets):
            return
        self.targets = [(rec, live) for rec, live in self.targets if not live]
        self.rec.streams = [rec for rec, _ in self.targets]
        self.warn(f"the Rerun viewer at {', '.join(self.viewers)} stopped taking data ({exc}; closed?); the session "
                  f"runs on without it" + self._file_note())

    def live_summary(self) -> str | None:
        """How far behind the live viewer was: per batch, from the oldest cycle in it being
        stored to the viewer's endpoint having taken the batch (an upper bound)."""
        lat = [x for s in self._streamers for x in s.live_latency_s]
        if not self.viewers or not lat:
            return None
        strides = sorted({s.live_stride for s in self._streamers if hasattr(s, "live_stride")})
        return (f"live view at {self.live_rate_hz:g} samples per session second (1 cycle in {strides[0]}; files: "
                f"every cycle): {len(lat)} batches, cycle to viewer p50 {np.percentile(lat, 50) * 1e3:.0f} ms, "
                f"max {max(lat) * 1e3:.0f} ms")

    def close(self) -> None:
        """Flush (bounded) and close every sink. Never raises: a session's data is in the
        recorder and its files whatever the viewer did."""
        if self._closed or not self.enabled:
            self._closed = True
            return
        self._closed = True
        if self._results:
            self._send_final_blueprint()
        for rec, live in self.targets:         # each stream on its own: a failure names its sink
            try:
                rec.flush(timeout_sec=self.flush_timeout_s)
            except Exception as exc:
                if live:
                    self.warn(f"the Rerun viewer at {', '.join(self.viewers)} did not take all data within "
                              f"{self.flush_timeout_s:g} s (closed?)" + self._file_note())
                elif not self.file_trouble(exc):
                    self.warn(f"the Rerun recording {', '.join(self.files)} was not written whole within "
                              f"{self.flush_timeout_s:g} s ({exc})")
        try:
            self.rec.disconnect()   # closes the files (writes their footer)
        except Exception as exc:
            self.warn(f"closing the Rerun sinks failed: {exc}")
        summary = self.live_summary()
        if summary:
            print(f"motor-twin: {summary}", file=sys.stderr, flush=True)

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
                 min_batch_cycles: int | None = None, label: str | None = None, together=None):
        self.tel = telemetry
        # what several axes do together (telemetry/axes_view.TogetherSender): the recorder
        # channels it claims go to its entities, not to this run's loop/ tree
        self.together = together
        self.rec = telemetry.rec
        self.batch_s = batch_s
        self.min_batch = min_batch_cycles          # None: batch_s of session time, set at start
        self.label = label
        self.sent = 0                 # cycles sent so far to the files
        self.live_sent = 0            # ... and to a live viewer (it gets its batches sooner)
        self.batches = 0
        self.send_s_max = 0.0         # longest single batch send (wall), for the benchmark
        self.error: Exception | None = None
        self.live_latency_s: list[float] = []    # per batch: cycle stored -> live viewer has it (bound)
        self._read_prev = None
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
        self._controller = info["controller"]
        session = info["session"]
        self.prefix = "/" + schema.entity_path(self.label or info["label"])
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
            "extra_channels": list(self._channels),
            "config": session_to_data(session),
        }
        rec, p = self.rec, self.prefix
        rec.log(f"{p}/{schema.SESSION_DOC}",
                rr.TextDocument(json.dumps(meta, indent=1)), static=True)
        rec.log(f"{p}/{schema.SESSION_TEXT}",
                rr.TextDocument(session_markdown(meta), media_type=rr.MediaType.MARKDOWN), static=True)
        self._band_um = session.encoder.resolution * 1e6
        self._log_styles(names, schema.run_color(p[1:], info["controller"], meta["run_order"]),
                         schema.line_width(meta["run_order"]))
        self._warm_up()
        if self.min_batch is None:
            self.min_batch = max(1, round(self.batch_s * session.rate_hz))
        self.file_batch = max(self.min_batch, round(FILE_BATCH_S * session.rate_hz))
        self._poll_s = min(0.1, max(0.02, self.min_batch * session.period_s / 2))
        self.live_stride = max(1, round(session.rate_hz / self.tel.live_rate_hz))
        self._read_prev = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name=f"rerun-{p[1:]}", daemon=True)
        self._thread.start()

    @property
    def _channels(self) -> list[str]:
        """The recorder's extra channels this run's tree shows (a drive may add its own
        after ``start``): all but those ``together`` sends."""
        claimed = self.together.channels if self.together is not None else ()
        return [name for name in self._recorder.channels if name not in claimed]

    def _log_styles(self, names, color, width: float) -> None:
        """Static series styles: names with units, the run's colour, references in colours
        no run uses (desired and truth near white, applied force yellow, bounds grey)."""
        rec, p, label = self.rec, self.prefix, self.prefix[1:]
        second = {"tracking/position_m": schema.REFERENCE, "force_N": schema.SECOND}
        for d in (*schema.DENSE, schema.COV_EIG):
            if len(d.names) == 1 or d.path not in second:      # one signal, or a pair of one kind
                own_plot = d.path.startswith("tracking/")          # z1, z2: one plot per run, thin
                colors, widths = [color] * len(d.names), [1.5 if own_plot else width] * len(d.names)
            else:   # the first of a pair drawn wide beneath the second: both show where they coincide
                colors, widths = [color, second[d.path]], [4.0, 1.5]
            # MinMax: zoomed out, the viewer keeps each pixel's extremes (its default averages
            # them away: a 8 um start-up peak was drawn as 2.5 um)
            rec.log(f"{p}/{d.path}", rr.SeriesLines(names=[f"{label} {n}" for n in d.names], colors=colors,
                                                   widths=widths, aggregation_policy="MinMax"), static=True)
        for name in self._channels:
            rec.log(f"{p}/{schema.EXTRA_PREFIX}{name}", rr.SeriesLines(names=f"{label} {schema.channel_title(name)}", colors=[color],
                                                                       widths=[width], aggregation_policy="MinMax"),
                    static=True)
        rec.log(f"{p}/{schema.Z1_BAND}", rr.SeriesLines(names=["-1 count", "+1 count"],
                                                       colors=[schema.BOUNDS, schema.BOUNDS]), static=True)
        rec.log(f"{p}/{schema.Z1_MARKS}", rr.SeriesLines(names=["-e_F [um]", "+e_F [um]"],
                                                        colors=[schema.MARK, schema.MARK], widths=[2, 2]),
                static=True)
        rec.log(f"{p}/{schema.Z1_PEAK}", rr.SeriesPoints(names="e_M [um]", colors=[schema.MARK], markers="circle",
                                                        marker_sizes=[6.0]), static=True)
        rec.log(f"{p}/{schema.EVENT_MARKS}", rr.SeriesPoints(names="fault / EMCY / quick stop", colors=[schema.MARK],
                                                            markers="cross", marker_sizes=[8.0]), static=True)
        for n in names:
            unit = f" [{_unit_of(n)}]" if _unit_of(n) else ""
            rec.log(f"{p}/{schema.estimate_path(n)}", rr.SeriesLines(names=f"{label} {n}{unit}", colors=[color], widths=[width]),
                    static=True)
            rec.log(f"{p}/{schema.error_path(n)}", rr.SeriesLines(names=f"{label} {n} error [%]", colors=[color],
                                                                    widths=[width], aggregation_policy="MinMax"),
                    static=True)
            rec.log(f"{p}/{schema.truth_path(n)}", rr.SeriesLines(names=f"true {n}{unit}", colors=[schema.REFERENCE]),
                    static=True)
            rec.log(f"{p}/{schema.bounds_path(n)}", rr.SeriesLines(names=[f"{n} min{unit}", f"{n} max{unit}"],
                                                                   colors=[schema.BOUNDS, schema.BOUNDS]),
                    static=True)

    def finish(self, report: dict) -> None:
        self._report = report

    def stop(self, ended_by: str | None | object = ...) -> None:
        """``ended_by``: what ended the run (one line), when stop runs in another process
        than the session (telemetry.child); by default the exception on its way out here."""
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
        if ended_by is ...:
            exc = sys.exc_info()[1]
            ended_by = None if exc is None else _exception_line(exc)
        ended = self._report.get("ended", "completed") if self._report is not None else None
        summary = {"cycles": count, "completed": ended == "completed", "ended": ended,
                   "ended_by": ended_by,
                   "last_cycle_start_s": self._trajectory.last_cycle_start(count * self._period_s),
                   "wall_s": self._report["wall_s"] if self._report else None,
                   "drive": self._report.get("drive") if self._report else None,
                   # the estimator's own window at the end (47): not recomputable from the signals
                   "excitation_online": ((self._report or {}).get("excitation") or {}).get("online")}
        try:
            self.rec.log(f"{self.prefix}/{schema.SUMMARY_DOC}",
                         rr.TextDocument(json.dumps(summary, indent=1)), static=True)
            if count:
                self._log_results(summary)
        except Exception as exc:
            self._fail(exc)

    def _send_excitation(self) -> None:
        """Eq. (47) per window, at each window's end (after the run: windows need all of it).
        A day's run is read from the recorder's store chunk by chunk (recorder.py)."""
        r = self._recorder
        if r.count < 3:
            return
        try:
            from motor_twin.control.excitation import excitation_series_chunked

            chunks = r.chunks(("position_m", "force_applied_N"))      # one chunk, or a day's in pieces
            series = excitation_series_chunked(self._session, self._trajectory, r.count, chunks)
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

    def _log_results(self, summary: dict) -> None:
        """At the end: +-e_F over the last motion cycle on the z1 plot, and the run's row in
        the results table (the metrics up to where it ended, if it ended early)."""
        r, p = self._recorder, self.prefix
        n, last_start = r.count, summary["last_cycle_start_s"]
        metrics = (self._report or {}).get("metrics") or recorded_tracking_metrics(r, last_start)
        first, peak, peak_z1 = recorded_marks(r, last_start)     # chunk by chunk: any length of run
        e_f = metrics["e_final_max_m"] * 1e6
        self.rec.send_columns(f"{p}/{schema.Z1_MARKS}", self._rows_index([first, n - 1]),
                              rr.Scalars.columns(scalars=np.array([[-e_f, e_f], [-e_f, e_f]])), strict=True)
        self.rec.send_columns(f"{p}/{schema.Z1_PEAK}", self._rows_index([peak]),
                              rr.Scalars.columns(scalars=np.array([peak_z1 * 1e6])), strict=True)
        row = dict(self._report) if self._report else {
            "controller": self._controller, "metrics": metrics, "parameters": self._final_parameters()}
        self.tel.add_result(p[1:], row, completed=summary["completed"])

    def _final_parameters(self) -> dict | None:
        r = self._recorder
        if not r.parameter_names:
            return None
        theta, truth = r.theta(r.count - 1)[-1], r.theta_true(r.count - 1)[-1]
        return parameter_errors(r.parameter_names, truth, theta, [hi - lo for lo, hi in self._bounds])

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
        """What was recorded since the last batch: to a live viewer every ``min_batch``
        cycles, to the files every ``file_batch`` (at the end, the rest to both)."""
        if self.error is not None:
            return
        read_at = time.perf_counter()
        count = self._recorder.count
        due = [(rec, live) for rec, live in self.tel.targets
               if count - (self.live_sent if live else self.sent) >= (1 if final else
                                                                      self.min_batch if live else self.file_batch)]
        if due:
            t0 = time.perf_counter()
            try:
                self._send(due, count)
            except Exception as exc:
                self._fail(exc)
                return
            self._read_prev = read_at
            self.batches += 1
            self.send_s_max = max(self.send_s_max, time.perf_counter() - t0)
        self._send_events_or_fail(final)

    def _fail(self, exc: Exception) -> None:
        if self.error is None:
            self.error = exc
            if not self.tel.file_trouble(exc):
                self.tel.warn(f"Rerun streaming of {self.prefix[1:]} stopped: {exc}" + self.tel._file_note())

    def _send(self, targets, stop: int) -> None:
        """Rows up to ``stop`` to ``targets``: each cycle to the files, every ``stride``-th
        (rows k with k % stride == 0) to a live viewer, so that it keeps up. However far
        this thread fell behind (a lockstep run outruns it; at the end it sends the rest),
        a chunk holds at most ``file_batch`` rows: a reader holds a chunk whole, so one
        chunk of a day's catch-up would cost it gigabytes."""
        # the live viewer first: the files' full-rate batch must not delay what a person watches
        for rec, live in sorted(targets, key=lambda target: not target[1]):
            for start in range(self.live_sent if live else self.sent, stop, self.file_batch):
                end = min(stop, start + self.file_batch)
                if not live:
                    self._send_to(rec, start, end, slice(None))
                    # the sink encodes and writes in a thread of its own: not waiting for it,
                    # a catch-up (the end of a lockstep run that outran this thread) queued
                    # the rest of the run in memory (4480 s: 540 MB, against 190 MB)
                    rec.flush(timeout_sec=FILE_FLUSH_TIMEOUT_S)
                    self.sent = end
                    continue
                t0 = time.perf_counter()
                stride = self.live_stride
                try:
                    self._send_to(rec, start, end, slice((-start) % stride, None, stride))
                    rec.flush(timeout_sec=LIVE_FLUSH_TIMEOUT_S)     # in the viewer's hands, not ours
                except Exception as exc:     # the viewer went away: the files go on
                    self.tel.live_lost(exc)
                    break
                self.live_sent = end
                self._live_latency(t0)

    def _live_latency(self, t_sent0: float) -> None:
        # the newest rows of this batch were stored at the latest just before this poll read
        # the count; the oldest just after the previous poll: that bounds cycle -> viewer
        now = time.perf_counter()
        self.live_latency_s.append(now - (self._read_prev if self._read_prev is not None else t_sent0))

    def _send_to(self, rec, start: int, stop: int, pick: slice) -> None:
        """Rows [start, stop) to one stream. ``pick``: every row (files), or every stride-th
        (a live viewer); there the per-cycle signals send, of each block of ``stride`` rows,
        the row where the entity's first signal is largest in magnitude, so that a live plot
        keeps the peaks (z1's start-up peak, a late cycle) which every 10th row would miss."""
        r, p = self._recorder, self.prefix
        t_all = r.view("t_s", start, stop)
        if not len(t_all[pick]):
            return
        rows_all = np.arange(start, stop, dtype=np.int64)
        stride = pick.step or 1

        def index_of(rows):
            return [rr.TimeColumn(schema.TIMELINE, duration=t_all[rows]),
                    rr.TimeColumn(schema.CYCLE, sequence=rows_all[rows])]

        def rows_of(first):
            return pick if stride == 1 else _block_peaks(first, stride)

        for d in schema.DENSE:
            cols = [r.view(s, start, stop) for s in d.signals]
            rows = rows_of(cols[0])
            values = cols[0][rows] if len(cols) == 1 else np.stack([c[rows] for c in cols], axis=1)
            if d.scale != 1.0:
                values = values * d.scale
            rec.send_columns(f"{p}/{d.path}", index_of(rows), rr.Scalars.columns(scalars=values), strict=True)
        band = self._band_um
        rec.send_columns(f"{p}/{schema.Z1_BAND}", self._sparse_index(t_all, start, np.array([0, stop - start - 1])),
                         rr.Scalars.columns(scalars=np.array([[-band, band], [-band, band]])), strict=True)
        for name in self._channels:
            values = r.view(name, start, stop)
            rows = rows_of(values)
            rec.send_columns(f"{p}/{schema.EXTRA_PREFIX}{name}", index_of(rows),
                             rr.Scalars.columns(scalars=values[rows]), strict=True)
        if self.together is not None:
            self.together.send(rec, r, start, stop, index_of, rows_of)
        index = index_of(pick)
        if r.parameter_names:
            self._send_estimates(rec, start, stop, index, pick)
        cov_cycles, gamma = r.covariance(start, stop)
        if len(cov_cycles):        # eigenvalues here, in the thread: never in the loop
            eig = np.linalg.eigvalsh(gamma)
            rec.send_columns(f"{p}/{schema.COV_EIG.path}",
                             [rr.TimeColumn(schema.TIMELINE, duration=r.view("t_s", start, stop)[cov_cycles - start]),
                              rr.TimeColumn(schema.CYCLE, sequence=cov_cycles)],
                             rr.Scalars.columns(scalars=np.stack([eig[:, 0], eig[:, -1]], axis=1)), strict=True)

    def _send_estimates(self, rec, start: int, stop: int, index, pick: slice) -> None:
        r, p = self._recorder, self.prefix
        theta = r.theta(start, stop)
        truth = r.theta_true(start, stop)
        t = r.view("t_s", start, stop)
        # Truth and bounds are piecewise constant: log them at the ends of the batch and
        # around every change only (a payload change steps the true mass), not per cycle.
        ends = np.array([0, len(t) - 1])
        for i, name in enumerate(r.parameter_names):
            rec.send_columns(f"{p}/{schema.estimate_path(name)}", index,
                             rr.Scalars.columns(scalars=theta[pick, i]), strict=True)
            col = truth[:, i]
            if np.isfinite(col).any():
                change = np.flatnonzero(col[1:] != col[:-1]) + 1
                rows = np.unique(np.concatenate([ends, change - 1, change]))
                rec.send_columns(f"{p}/{schema.truth_path(name)}", self._sparse_index(t, start, rows),
                                 rr.Scalars.columns(scalars=col[rows]), strict=True)
            lo, hi = self._bounds[i]
            rec.send_columns(f"{p}/{schema.bounds_path(name)}", self._sparse_index(t, start, ends),
                             rr.Scalars.columns(scalars=np.array([[lo, hi], [lo, hi]])), strict=True)
            if np.isfinite(col).all():
                # signed error in % of the truth (of the bounds' width where the truth is 0),
                # as metrics.parameter_errors: convergence at a scale where it can be seen;
                # derived for display, so every ERROR_EVERY-th cycle is enough (files stay small)
                ref = np.where(col != 0, np.abs(col), hi - lo)
                err = 100.0 * (theta[:, i] - col) / ref
                rows = np.arange(start, stop, dtype=np.int64)[pick]
                keep = rows % ERROR_EVERY == 0 if (pick.step or 1) < ERROR_EVERY else slice(None)
                rec.send_columns(f"{p}/{schema.error_path(name)}",
                                 [rr.TimeColumn(schema.TIMELINE, duration=t[pick][keep]),
                                  rr.TimeColumn(schema.CYCLE, sequence=rows[keep])],
                                 rr.Scalars.columns(scalars=err[pick][keep]), strict=True)

    def _rows_index(self, rows):
        """The timelines of a few rows of the run, each read on its own."""
        rows = np.asarray(rows, dtype=np.int64)
        t = np.array([self._recorder.view("t_s", k, k + 1)[0] for k in rows])
        return [rr.TimeColumn(schema.TIMELINE, duration=t), rr.TimeColumn(schema.CYCLE, sequence=rows)]

    @staticmethod
    def _sparse_index(t, start, rows):
        return [rr.TimeColumn(schema.TIMELINE, duration=t[rows]),
                rr.TimeColumn(schema.CYCLE, sequence=start + rows.astype(np.int64))]

    def _send_events_or_fail(self, final: bool) -> None:
        try:
            self._send_events(final)
        except Exception as exc:
            self._fail(exc)

    def _send_events(self, final: bool = False) -> None:
        """Events at the time of the cycle they happened in: ``t_s`` of the recorder row they
        were stamped with (not row * period, which differs once cycles were missed). An event
        whose row is not stored yet waits for it (or, at the end, takes the last row's time
        plus one period). Faults, EMCY and quick stops are also points on the z1 plot."""
        r = self._recorder
        stored = r.count
        events = r.events_since(self._events_sent)
        if not final:
            events = [e for e in events if e[0] < stored]
        if not events:
            return
        self._events_sent += len(events)
        rows = np.array([k for k, _, _ in events], dtype=np.int64)
        after = (r.view("t_s", stored - 1, stored)[0] if stored else -self._period_s) + self._period_s
        # each event's own row (a day's run is not read whole for a few events)
        t = np.array([r.view("t_s", k, k + 1)[0] if k < stored else after for k in rows])
        z1_um = np.array([r.view("z1_m", min(k, stored - 1), min(k, stored - 1) + 1)[0] * 1e6 if stored else 0.0
                          for k in rows])
        index = [rr.TimeColumn(schema.TIMELINE, duration=t), rr.TimeColumn(schema.CYCLE, sequence=rows)]
        self.rec.send_columns(f"{self.prefix}/{schema.EVENTS}", index,
                              rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
                              strict=True)
        marked = np.array([_is_alarm(level, text) for _, level, text in events])
        if marked.any() and stored:
            self.rec.send_columns(f"{self.prefix}/{schema.EVENT_MARKS}",
                                  [rr.TimeColumn(schema.TIMELINE, duration=t[marked]),
                                   rr.TimeColumn(schema.CYCLE, sequence=rows[marked])],
                                  rr.Scalars.columns(scalars=z1_um[marked]), strict=True)


def _block_peaks(values: np.ndarray, stride: int) -> np.ndarray:
    """Of each block of ``stride`` rows (the last may be shorter), the row where |value| is
    largest: one row in ``stride``, peaks kept."""
    n = len(values)
    padded = np.full(-(-n // stride) * stride, -1.0)
    padded[:n] = np.abs(values)
    padded[:n][np.isnan(padded[:n])] = np.inf      # a NaN is shown, never hidden by a block
    blocks = padded.reshape(-1, stride)
    return np.argmax(blocks, axis=1) + np.arange(len(blocks)) * stride


def _is_alarm(level: str, text: str) -> bool:
    """A fault, an EMCY or a quick stop: marked on the tracking plot."""
    return level in ("WARN", "ERROR", "CRITICAL") or "quick stop" in text.lower() or "EMCY" in text
