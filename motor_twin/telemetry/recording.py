"""Reading a motor_twin recording (.rrd) back: signals, metadata, the run's report.

Uses Rerun's chunk reader (``rerun.chunk.RrdReader``, pyarrow record batches). Every
check that can fail on user input -- not a recording, a truncated one, one written by
another application -- raises :class:`RecordingError` with one line that says which.
The report is rebuilt from the recorded signals with the same function the session uses
(``telemetry.report.assemble_report``), so ``inspect`` and ``run`` agree by construction.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motor_twin.telemetry import schema
from motor_twin.telemetry.report import assemble_report


class RecordingError(Exception):
    """A file that cannot be read as a motor_twin recording; the message says why."""


@dataclass
class RecordedRun:
    """One run of a recording: metadata and per-cycle signals (SI units, as the recorder)."""
    source: str
    label: str
    meta: dict
    summary: dict
    cycle: np.ndarray              # the row: the i-th cycle run (the ``cycle`` timeline), int64
    signals: dict[str, np.ndarray] = field(default_factory=dict)   # recorder signal name -> values
    estimates: dict[str, np.ndarray] = field(default_factory=dict)  # parameter -> per-cycle estimate
    truth: dict[str, np.ndarray] = field(default_factory=dict)      # parameter -> per-cycle truth (ffill)
    channels: dict[str, np.ndarray] = field(default_factory=dict)   # extra channels
    events: list[tuple[int, str, str]] = field(default_factory=list)
    # (cycles, lambda_min, lambda_max) of Gamma at its sampled cycles; empty for PID
    gamma_eig: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    # the scheduled cycle k each row ran, from its recorded ``session_time``: the row itself
    # in lockstep, more than the row once a realtime clock missed cycles (it skips them)
    scheduled: np.ndarray | None = None

    @property
    def t_s(self) -> np.ndarray:
        # t = k * Ts of the cycle each row ran, exactly as the session loop computes it
        # (bit-identical, so e_F's "t >= last_cycle_start_s" selects the same cycles as in the
        # run). Not row * Ts: after missed cycles the rows fall behind the session's clock.
        k = self.scheduled if self.scheduled is not None else self.cycle
        return k * self.meta["period_s"]

    def report(self) -> dict:
        names = [p["name"] for p in self.meta["parameters"]]
        have = bool(names) and len(self.cycle) > 0
        report = assemble_report(
            controller=self.meta["controller"], rate_hz=self.meta["rate_hz"], t_s=self.t_s,
            z1_m=self.signals["z1_m"], force_cmd_N=self.signals["force_cmd_N"],
            compute_us=self.signals["compute_us"], last_cycle_start_s=self.summary["last_cycle_start_s"],
            parameter_names=names,
            theta_final=[self.estimates[n][-1] for n in names] if have else [],
            truth_final=[self.truth[n][-1] for n in names] if have else [],
            bounds_lo=[p["lo"] for p in self.meta["parameters"]],
            bounds_hi=[p["hi"] for p in self.meta["parameters"]],
            wall_s=self.summary.get("wall_s") or 0.0, robust=self._robust(),
            drive_stats=self.summary.get("drive"))
        model = (self.meta.get("config") or {}).get("motor", {}).get("model")
        report["command"] = "voltage_V" if model == "electrical" else "force_N"
        # how the run ended: recorded by the session; a recording cut short by something else
        # (a crash, a kill) says what it saw
        report["ended"] = self.summary.get("ended") or (
            "completed" if self.summary.get("completed") else f"cut short: {self.summary.get('ended_by') or 'unknown'}")
        if len(self.cycle) > 2 and "position_m" in self.signals and "force_applied_N" in self.signals:
            # eq. (47) from the recorded position and applied force, as the session computes it
            from motor_twin.control.excitation import scalar_excitation

            session = self.session()
            report["excitation"] = scalar_excitation(session, self._trajectory(session),
                                                     self.signals["position_m"],
                                                     self.signals["force_applied_N"])
        return report

    @staticmethod
    def _trajectory(session):
        from motor_twin.control.trajectory import build_trajectory

        # the session's own default: the trajectory spans duration_s, else 10 s
        return build_trajectory(session.trajectory,
                                session.duration_s if session.duration_s is not None else 10.0)

    def session(self):
        """The run's Session, rebuilt from the resolved config stored in the recording."""
        from motor_twin.config import Session, build, check_consistency

        session = build(Session, self.meta["config"], "")
        check_consistency(session)
        return session

    def _robust(self) -> dict | None:
        # The Theorem 1 section, recomputed from the recorded z1, z2 with the run's own
        # config and trajectory, exactly as the session computes it.
        kind = self.meta["controller"]
        if kind not in ("diarc", "iarc", "darc"):
            return None
        from motor_twin.control.robust import theorem1_report
        from motor_twin.control.trajectory import build_trajectory

        session = self.session()
        # the session's own default: the trajectory spans duration_s, else 10 s
        trajectory = build_trajectory(session.trajectory,
                                      session.duration_s if session.duration_s is not None else 10.0)
        return theorem1_report(session, trajectory, self.t_s, self.signals["z1_m"],
                               self.signals["z2_m_s"], fast_term=kind == "diarc")

    def table(self) -> dict[str, np.ndarray]:
        """Every per-cycle column, named with its unit, for CSV / Parquet export."""
        return {name: values for name, (_, values) in self.columns().items()}

    def columns(self) -> dict[str, tuple[str, np.ndarray]]:
        """{column name: (unit, per-cycle values)}; the name ends in its unit (``z1_m``,
        ``estimate_mass_kg``), the unit is also given alone (Parquet field metadata).
        Estimates come with their truth and their bounds (constant columns)."""
        n = len(self.cycle)
        cols: dict[str, tuple[str, np.ndarray]] = {"cycle": ("count", self.cycle), "t_s": ("s", self.t_s)}
        for name, values in self.signals.items():
            cols[name] = (SIGNAL_UNITS.get(name, _unit_from_name(name)), values)
        for p in self.meta["parameters"]:
            name, unit = p["name"], p.get("unit", "")
            tail = f"_{_unit_slug(unit)}" if unit else ""
            cols[f"estimate_{name}{tail}"] = (unit, self.estimates[name])
            cols[f"true_{name}{tail}"] = (unit, self.truth[name])
            cols[f"{name}_min{tail}"] = (unit, np.full(n, p["lo"], dtype=float))
            cols[f"{name}_max{tail}"] = (unit, np.full(n, p["hi"], dtype=float))
        for name, values in self.channels.items():
            cols[name] = (_unit_from_name(name), values)
        return cols


SIGNAL_UNITS = {"gamma_trace": "mixed (sum of the parameters' squared units)", "excitation": "1",
                "adapting": "0/1", "z2_m_s": "m/s"}
_SUFFIX_UNITS = (("_m_s", "m/s"), ("_pct", "%"), ("_us", "us"), ("_cycles", "count"), ("_N", "N"), ("_m", "m"),
                 ("_s", "s"))


def _unit_from_name(name: str) -> str:
    return next((unit for suffix, unit in _SUFFIX_UNITS if name.endswith(suffix)), "")


def _unit_slug(unit: str) -> str:
    """A unit as a column-name suffix: N*s/m -> Ns_per_m."""
    return unit.replace("*", "").replace("/", "_per_").replace(" ", "")


def _text(batch, column: str) -> str:
    return batch.column(column).to_pylist()[0][0]


def _scalars(batches) -> tuple[np.ndarray, np.ndarray]:
    """(cycle, values) of a Scalars entity from its chunks, sorted by cycle; values 1-D for a
    single series, (n, series) for several."""
    cyc, vals = [], []
    for b in batches:
        if "Scalars:scalars" not in b.schema.names or schema.CYCLE not in b.schema.names:
            continue                     # the static SeriesLines style of the same entity
        col = b.column("Scalars:scalars")
        width = len(col[0]) if len(col) else 1
        flat = col.flatten().to_numpy(zero_copy_only=False)
        cyc.append(b.column(schema.CYCLE).to_numpy())
        vals.append(flat.reshape(-1, width) if width > 1 else flat)
    if not cyc:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    cycle = np.concatenate(cyc)
    values = np.concatenate(vals)
    order = np.argsort(cycle, kind="stable")
    return cycle[order], values[order]


def _session_time_ns(batches) -> tuple[np.ndarray, np.ndarray]:
    """(cycle, session_time in ns) of a Scalars entity's samples, sorted by cycle."""
    cyc, tns = [], []
    for b in batches:
        names = b.schema.names
        if "Scalars:scalars" not in names or schema.CYCLE not in names or schema.TIMELINE not in names:
            continue
        cyc.append(b.column(schema.CYCLE).to_numpy())
        tns.append(b.column(schema.TIMELINE).to_numpy().astype("timedelta64[ns]").astype(np.int64))
    if not cyc:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    cycle, t_ns = np.concatenate(cyc), np.concatenate(tns)
    order = np.argsort(cycle, kind="stable")
    return cycle[order], t_ns[order]


def _read_chunks(path: Path):
    """{entity path: [record batches]} of the first motor_twin recording in the file."""
    try:
        from rerun.chunk import RrdReader
    except ImportError as exc:   # pragma: no cover - rerun-sdk is a dependency
        raise RecordingError(f"{path}: cannot read recordings without rerun-sdk ({exc})") from None
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory, not a recording")
    with warnings.catch_warnings(record=True) as said:
        # a file cut short has no footer: Rerun warns and scans; our own checks say "truncated"
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            stores = reader.recordings()
            if not stores:
                raise RecordingError(f"{path}: a Rerun file without any recording in it")
            ours = [s for s in stores if s.application_id == schema.APPLICATION_ID]
            if not ours:
                raise RecordingError(f"{path}: a Rerun recording of another application "
                                     f"({stores[0].application_id!r}), not of motor_twin")
            entities: dict[str, list] = {}
            for chunk in reader.stream(store=ours[0]):
                entities.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
        except RecordingError:
            raise
        except Exception as exc:       # Rerun says RuntimeError / ValueError with its reason
            reason = str(exc).split(": ", 1)[-1] if "Failed to read RRD" in str(exc) else str(exc)
            if "FourCC" in reason or "too small" in reason:
                raise RecordingError(f"{path}: not a Rerun recording ({reason})") from None
            raise RecordingError(f"{path}: unreadable or truncated recording ({reason})") from None
    if any("no footer" in str(w.message) for w in said):
        entities[_NO_FOOTER] = []
    return entities


_NO_FOOTER = "\0no footer"      # marks a file that ended without Rerun's footer (cut short)


def read_recording(path: str | Path) -> list[RecordedRun]:
    """All runs in a motor_twin recording, in the order they were logged."""
    path = Path(path)
    entities = _read_chunks(path)
    runs = []
    for ent, batches in entities.items():
        if not ent.endswith("/" + schema.SESSION_DOC):
            continue
        prefix = ent[: -len(schema.SESSION_DOC) - 1]
        try:
            meta = json.loads(_text(batches[-1], "TextDocument:text"))
        except (KeyError, IndexError, ValueError):
            raise RecordingError(f"{path}: {ent}: session metadata is not readable") from None
        if meta.get("format") != schema.FORMAT:
            raise RecordingError(f"{path}: {ent} is not motor_twin session metadata")
        if meta.get("version") != schema.FORMAT_VERSION:
            raise RecordingError(f"{path}: recording format version {meta.get('version')}; this "
                                 f"motor_twin reads version {schema.FORMAT_VERSION}")
        summary_batches = entities.get(f"{prefix}/{schema.SUMMARY_DOC}")
        if not summary_batches:
            raise RecordingError(f"{path}: truncated recording: run {prefix[1:]!r} has no "
                                 f"end-of-session record (cut short, or still being written)")
        summary = json.loads(_text(summary_batches[-1], "TextDocument:text"))
        runs.append(_assemble_run(path, prefix, meta, summary, entities))
    if not runs:
        if _NO_FOOTER in entities:
            raise RecordingError(f"{path}: truncated recording: no footer and no motor_twin session metadata "
                                 f"in what is there (cut short, or still being written)")
        raise RecordingError(f"{path}: a Rerun recording without motor_twin session metadata")
    return sorted(runs, key=lambda r: r.meta.get("run_order", 0))


def _assemble_run(path, prefix, meta, summary, entities) -> RecordedRun:
    expected = summary.get("cycles")
    cycle_ref = None
    run = RecordedRun(str(path), prefix[1:], meta, summary, np.zeros(0, dtype=np.int64))

    def dense(entity):
        nonlocal cycle_ref
        cycle, values = _scalars(entities.get(f"{prefix}/{entity}", []))
        if cycle_ref is None:
            cycle_ref = cycle
        if len(cycle) != len(cycle_ref) or (expected is not None and len(cycle) != expected) \
                or not np.array_equal(cycle, cycle_ref):
            raise RecordingError(f"{path}: truncated recording: {prefix}/{entity} has {len(cycle)} of "
                                 f"{expected} cycles")
        return values

    for d in schema.DENSE:
        values = dense(d.path)
        for i, sig in enumerate(d.signals):
            col = values[:, i] if values.ndim == 2 else values
            run.signals[sig] = col / d.scale if d.scale != 1.0 else col
    for p in meta["parameters"]:
        n = p["name"]
        run.estimates[n] = dense(schema.estimate_path(n))
        tc, tv = _scalars(entities.get(f"{prefix}/{schema.truth_path(n)}", []))
        if len(tc):    # piecewise constant: forward-fill onto every cycle
            idx = np.clip(np.searchsorted(tc, cycle_ref, side="right") - 1, 0, len(tc) - 1)
            run.truth[n] = tv[idx]
        else:
            run.truth[n] = np.full(len(cycle_ref), math.nan)
    for name in meta.get("extra_channels", []):
        run.channels[name] = dense(schema.EXTRA_PREFIX + name)
    ec, ev = _scalars(entities.get(f"{prefix}/{schema.COV_EIG.path}", []))
    if len(ec):
        run.gamma_eig = (ec, ev[:, 0], ev[:, 1])
    for b in entities.get(f"{prefix}/{schema.EVENTS}", []):
        if "TextLog:text" not in b.schema.names:
            continue
        for k, text, level in zip(b.column(schema.CYCLE).to_pylist(), b.column("TextLog:text").to_pylist(),
                                  b.column("TextLog:level").to_pylist()):
            run.events.append((k, level[0] if level else "", text[0]))
    run.cycle = cycle_ref if cycle_ref is not None else np.zeros(0, dtype=np.int64)
    run.scheduled = _scheduled_cycles(path, prefix, entities, run.cycle, meta["period_s"])
    return run


def _scheduled_cycles(path, prefix, entities, cycle, period_s: float) -> np.ndarray:
    """The cycle k each row ran, from the session_time the sink logged with it (t = k Ts,
    stored in whole ns): rounded back to k, so k * Ts is the loop's own t to the bit."""
    d = schema.DENSE[0]
    tc, t_ns = _session_time_ns(entities.get(f"{prefix}/{d.path}", []))
    if not np.array_equal(tc, cycle):
        raise RecordingError(f"{path}: truncated recording: {prefix}/{d.path} has {len(tc)} of "
                             f"{len(cycle)} session times")
    k = np.rint(t_ns / (period_s * 1e9)).astype(np.int64)
    if len(k) and (np.any(k < cycle) or np.any(np.diff(k) <= 0)):
        raise RecordingError(f"{path}: {prefix}/{d.path}: session_time is not on the cycle grid "
                             f"of {period_s:g} s (not increasing, or behind its cycle)")
    return k
