"""The health store: one SQLite file (standard library), schema in docs/health.md.

Several processes may append at once (two shells, a sweep's workers): the file is in WAL
mode and every connection waits up to ``BUSY_TIMEOUT_S`` for a lock instead of failing
with "database is locked". A session's records go in one transaction (``BEGIN IMMEDIATE``:
the session numbers are read and written under the one write lock), so a Ctrl-C or a
``kill -9`` leaves either the whole session or none of it.

A history is one (axis, controller): the estimates of different controllers on one axis
differ (DARC's are biased), so each is compared only with its own past. ``session`` numbers
a history's records 1, 2, ... in the order they were appended.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

from motor_twin.health.record import Estimate, Record

FORMAT = "motor-twin health store"
SCHEMA_VERSION = 1
BUSY_TIMEOUT_S = 30.0

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE records (
    id INTEGER PRIMARY KEY,
    axis TEXT NOT NULL, controller TEXT NOT NULL, session INTEGER NOT NULL,
    wall_s REAL NOT NULL, rate_hz REAL NOT NULL, trajectory TEXT NOT NULL, duration_s REAL NOT NULL,
    ended TEXT NOT NULL, e_rms_m REAL, e_final_m REAL, speed_rms_m_s REAL, speed_peak_m_s REAL,
    temperature_C REAL, axis_name TEXT NOT NULL DEFAULT '', revision TEXT NOT NULL DEFAULT '',
    source TEXT NOT NULL DEFAULT 'run',
    UNIQUE (axis, controller, session));
CREATE TABLE estimates (
    record_id INTEGER NOT NULL REFERENCES records(id), parameter TEXT NOT NULL,
    value REAL, se REAL, identified INTEGER NOT NULL, share REAL, true_value REAL,
    PRIMARY KEY (record_id, parameter));
CREATE TABLE baselines (
    axis TEXT NOT NULL, controller TEXT NOT NULL, first_session INTEGER NOT NULL,
    last_session INTEGER NOT NULL, PRIMARY KEY (axis, controller));
CREATE TABLE life_events (
    axis TEXT NOT NULL, parameter TEXT NOT NULL, kind TEXT NOT NULL, onset_session INTEGER NOT NULL,
    size REAL NOT NULL);
"""

RECORD_COLUMNS = ("axis", "controller", "session", "wall_s", "rate_hz", "trajectory", "duration_s", "ended",
                  "e_rms_m", "e_final_m", "speed_rms_m_s", "speed_peak_m_s", "temperature_C", "axis_name",
                  "revision", "source")


class StoreError(Exception):
    """A store that cannot be used: missing, empty, corrupt, another program's, too new.
    One line naming the file; bad input (exit 2)."""


def _nan_to_none(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def _none_to_nan(x):
    return math.nan if x is None else x


class HealthStore:
    """An open store. ``HealthStore.create_or_open(path)`` for a writer (creates a new
    file), ``HealthStore.open_existing(path)`` for a reader (refuses a missing one)."""

    def __init__(self, path: str | Path, conn: sqlite3.Connection):
        self.path = str(path)
        self._conn = conn

    # ---- opening -------------------------------------------------------------------------
    @classmethod
    def create_or_open(cls, path: str | Path) -> "HealthStore":
        p = Path(path)
        if p.is_dir():
            raise StoreError(f"health store {path}: is a directory; give a file name")
        if not p.resolve().parent.is_dir():
            raise StoreError(f"health store {path}: directory {p.resolve().parent} does not exist")
        store = cls(path, cls._connect(path))
        store._init_or_check(create=True)
        return store

    @classmethod
    def open_existing(cls, path: str | Path) -> "HealthStore":
        p = Path(path)
        if not p.exists():
            raise StoreError(f"health store {path}: no such file")
        if p.is_dir():
            raise StoreError(f"health store {path}: is a directory, not a store")
        if p.stat().st_size == 0:
            raise StoreError(f"health store {path}: the file is empty, not a store "
                             f"(run or compare with --health {path} writes one)")
        store = cls(path, cls._connect(path))
        store._init_or_check(create=False)
        return store

    @staticmethod
    def _connect(path) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S, isolation_level=None)
            conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        except sqlite3.Error as exc:
            raise StoreError(f"health store {path}: cannot open ({exc})") from None
        return conn

    def _init_or_check(self, create: bool) -> None:
        conn = self._conn
        try:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not tables and create:
                conn.execute("PRAGMA journal_mode = WAL")
                conn.execute("BEGIN IMMEDIATE")
                try:
                    # another process may have created it between our look and our lock
                    if not conn.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table'").fetchone()[0]:
                        for stmt in filter(str.strip, _SCHEMA.split(";")):
                            conn.execute(stmt)
                        conn.execute("INSERT INTO meta VALUES ('format', ?), ('schema_version', ?)",
                                     (FORMAT, str(SCHEMA_VERSION)))
                    conn.execute("COMMIT")
                except BaseException:
                    conn.execute("ROLLBACK")
                    raise
                tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "meta" not in tables:
                raise StoreError(f"health store {self.path}: an SQLite file of another program (no meta table), "
                                 f"not a motor-twin health store")
            meta = dict(conn.execute("SELECT key, value FROM meta"))
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"health store {self.path}: not a readable SQLite store ({exc})") from None
        if meta.get("format") != FORMAT:
            raise StoreError(f"health store {self.path}: its meta table names {meta.get('format')!r}, "
                             f"not a motor-twin health store")
        version = int(meta.get("schema_version", "0") or 0)
        if version > SCHEMA_VERSION:
            raise StoreError(f"health store {self.path}: schema version {version} is newer than this "
                             f"motor-twin reads ({SCHEMA_VERSION}); update motor-twin")
        if version < 1:
            raise StoreError(f"health store {self.path}: no schema version; not a store this program wrote")

    def close(self) -> None:
        self._conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- writing -------------------------------------------------------------------------
    def append_session(self, records: list[Record]) -> list[int]:
        """Append one session's records (one per axis and controller) in one transaction;
        their session numbers in their histories."""
        conn = self._conn
        numbers = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:
                for r in records:
                    last = conn.execute("SELECT max(session) FROM records WHERE axis = ? AND controller = ?",
                                        (r.axis, r.controller)).fetchone()[0]
                    number = (last or 0) + 1
                    cur = conn.execute(
                        f"INSERT INTO records ({', '.join(RECORD_COLUMNS)}) VALUES ({', '.join('?' * len(RECORD_COLUMNS))})",
                        (r.axis, r.controller, number, r.wall_s, r.rate_hz, r.trajectory, r.duration_s, r.ended,
                         _nan_to_none(r.e_rms_m), _nan_to_none(r.e_final_m), _nan_to_none(r.speed_rms_m_s),
                         _nan_to_none(r.speed_peak_m_s), _nan_to_none(r.temperature_C), r.axis_name, r.revision,
                         r.source))
                    conn.executemany(
                        "INSERT INTO estimates VALUES (?, ?, ?, ?, ?, ?, ?)",
                        [(cur.lastrowid, e.name, _nan_to_none(e.value), _nan_to_none(e.se), int(bool(e.identified)),
                          _nan_to_none(e.share), _nan_to_none(e.true)) for e in r.estimates])
                    numbers.append(number)
                conn.execute("COMMIT")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
        except sqlite3.Error as exc:
            raise StoreError(f"health store {self.path}: appending failed ({exc})") from None
        return numbers

    def set_baseline(self, axis: str, controller: str, first: int, last: int) -> None:
        with self._tx():
            self._conn.execute("INSERT OR REPLACE INTO baselines VALUES (?, ?, ?, ?)", (axis, controller, first, last))

    def add_life_event(self, axis: str, parameter: str, kind: str, onset: int, size: float) -> None:
        with self._tx():
            self._conn.execute("INSERT INTO life_events VALUES (?, ?, ?, ?, ?)", (axis, parameter, kind, onset, size))

    def _tx(self):
        store = self

        class _Tx:
            def __enter__(self_):
                store._conn.execute("BEGIN IMMEDIATE")

            def __exit__(self_, exc_type, *_):
                store._conn.execute("COMMIT" if exc_type is None else "ROLLBACK")
        return _Tx()

    # ---- reading -------------------------------------------------------------------------
    def _query(self, sql: str, args=()) -> list[tuple]:
        try:
            return self._conn.execute(sql, args).fetchall()
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"health store {self.path}: reading failed ({exc})") from None

    def histories(self) -> list[tuple[str, str]]:
        """(axis, controller) of every history, in order."""
        return [tuple(r) for r in self._query("SELECT DISTINCT axis, controller FROM records ORDER BY axis, controller")]

    def count(self) -> int:
        return self._query("SELECT count(*) FROM records")[0][0]

    def records(self, axis: str | None = None, controller: str | None = None) -> list[Record]:
        """Records in session order, with their estimates; ``session`` set on each."""
        where, args = [], []
        if axis is not None:
            where.append("axis = ?")
            args.append(axis)
        if controller is not None:
            where.append("controller = ?")
            args.append(controller)
        clause = f"WHERE {' AND '.join(where)}" if where else ""
        rows = self._query(f"SELECT id, {', '.join(RECORD_COLUMNS)} FROM records {clause} "
                           f"ORDER BY axis, controller, session", args)
        ests: dict[int, list[Estimate]] = {}
        ids = [r[0] for r in rows]
        for i in range(0, len(ids), 900):          # SQLite's limit of bound parameters
            part = ids[i:i + 900]
            for rid, name, value, se, ident, share, true in self._query(
                    f"SELECT record_id, parameter, value, se, identified, share, true_value FROM estimates "
                    f"WHERE record_id IN ({', '.join('?' * len(part))}) ORDER BY rowid", part):
                ests.setdefault(rid, []).append(Estimate(name, _none_to_nan(value), _none_to_nan(se), bool(ident),
                                                         _none_to_nan(share), _none_to_nan(true)))
        out = []
        for row in rows:
            d = dict(zip(RECORD_COLUMNS, row[1:]))
            session = d.pop("session")
            rec = Record(session=session, **{k: (_none_to_nan(v) if k in ("e_rms_m", "e_final_m", "speed_rms_m_s", "speed_peak_m_s")
                                else v) for k, v in d.items()}, estimates=ests.get(row[0], []))
            out.append(rec)
        return out

    def baseline_marks(self) -> dict[tuple[str, str], tuple[int, int]]:
        return {(a, c): (f, t) for a, c, f, t in self._query("SELECT * FROM baselines")}

    def life_events(self) -> list[tuple[str, str, str, int, float]]:
        return [tuple(r) for r in self._query("SELECT * FROM life_events ORDER BY axis, onset_session")]
