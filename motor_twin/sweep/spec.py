"""A sweep file: a base session plus axes, expanded into runs.

    base: configs/disturbed.yaml        # any session file (relative to the sweep file); --set applies to it
    samples: 2000                       # random samples (seeded); grid axes multiply
    seed: 1
    batch: 250                          # sessions per batch (the unit of work, progress and Dask tasks)
    axes:
      motor.mass: {uniform: [1.25, 4.25]}
      motor.viscous: {loguniform: [5, 17.5]}
      motor.ripple.amplitude: {choice: [0, 2.5]}
      controller.k1: {linspace: [150, 450, 4]}     # a grid of 4 values
      controller.kind: [diarc, iarc, darc]         # a list is a grid axis
    report: {heatmap: [motor.mass, motor.coulomb], metric: e_rms_m}

Run r = sample s x grid point g. A random value depends only on (seed, sample, axis name):
the same sweep draws the same sessions whichever worker runs them, and adding a grid axis
does not change the samples. Every value is checked before anything runs: each grid value,
and both ends of each random range, must make a valid session (``load_session``); errors
name the key, one line.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motor_twin.config import ConfigError, load_session, session_data, session_from_data, set_value
from motor_twin.config.loader import session_with_values
from motor_twin.config.safe_text import clip, quoted, read_utf8
from motor_twin.config.yaml_file import read_yaml_file

TOP_KEYS = ("base", "samples", "seed", "batch", "axes", "report")
RANDOM_KINDS = ("uniform", "loguniform", "choice", "randint")
GRID_KINDS = ("linspace", "grid")
MAX_RUNS = 10_000_000


class SweepError(ConfigError):
    """A bad sweep file: one line naming the key (exit code 2)."""


@dataclass(frozen=True)
class Axis:
    key: str
    kind: str              # grid | uniform | loguniform | choice | randint
    values: tuple = ()     # grid and choice values
    lo: float = 0.0
    hi: float = 0.0

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS

    def draw(self, seed: int, sample: int):
        """The value of this axis for ``sample``: a function of (seed, sample, key) only."""
        rng = np.random.default_rng([seed, sample, zlib.crc32(self.key.encode())])
        if self.kind == "uniform":
            return float(rng.uniform(self.lo, self.hi))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))
        if self.kind == "randint":
            return int(rng.integers(int(self.lo), int(self.hi) + 1))
        return self.values[int(rng.integers(len(self.values)))]


@dataclass
class Run:
    run: int               # sample * grid points + grid index: the key a rerun skips by
    sample: int
    values: dict           # dotted key -> value


@dataclass
class Sweep:
    path: str
    base: str | None
    overrides: tuple
    samples: int
    seed: int
    batch: int
    axes: list[Axis]
    heatmap: tuple[str, str] | None
    metric: str
    digest: str = field(default="")
    _base_data: tuple | None = field(default=None, repr=False)
    _base_session: object = field(default=None, repr=False)

    @property
    def grid_axes(self) -> list[Axis]:
        return [a for a in self.axes if not a.random]

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def grid(self) -> list[dict]:
        axes = self.grid_axes
        return [dict(zip([a.key for a in axes], combo))
                for combo in itertools.product(*[a.values for a in axes])] or [{}]

    def runs(self) -> list[Run]:
        grid = self.grid()
        rand = [a for a in self.axes if a.random]
        out = []
        for s in range(max(1, self.samples)):
            drawn = {a.key: a.draw(self.seed, s) for a in rand}
            for g, point in enumerate(grid):
                values = {}
                for a in self.axes:          # in the file's order
                    values[a.key] = drawn[a.key] if a.random else point[a.key]
                out.append(Run(s * len(grid) + g, s, values))
        return out

    def session(self, values: dict):
        """The session of one run: base, --set, then the axis values (as --set would put
        them, without the round trip through YAML text). An axis of plain fields (seed, a
        mass, a gain, a controller kind) replaces them in the base session, built once, and
        the session's checks run again; any other axis builds the session from its data."""
        if self._base_data is None:
            self._base_data = session_data(self.base, list(self.overrides))
        data, base_dir = self._base_data
        if self._base_session is None:
            try:
                self._base_session = session_from_data(dict(data), base_dir)
            except ConfigError:
                self._base_session = False          # the base alone is refused: every run builds its own
        if self._base_session:
            try:
                quick = session_with_values(self._base_session, values)
            except ConfigError:
                quick = None                        # the error as building from the data words it
            if quick is not None:
                return quick
        data = dict(data)
        for k, v in values.items():
            _own_path(data, k)
            set_value(data, k, copy.deepcopy(v))
        return session_from_data(data, base_dir)


def _own_path(data: dict, key: str) -> None:
    """Copies of the mappings of ``data`` along the dotted ``key``, so that setting it leaves
    the base session's data as it was; the other sections stay shared, read only (building a
    session never writes to its data), instead of a deep copy of the whole tree per run."""
    node = data
    for part in key.split(".")[:-1]:
        child = node.get(part)
        if not isinstance(child, dict):
            return
        node[part] = child = dict(child)
        node = child


def override(key: str, value) -> str:
    """``key=value`` with the value as JSON (which YAML reads back exactly)."""
    return f"{key}={json.dumps(value)}"


def cell(value):
    """A swept value as a table cell: numbers and strings as they are, anything else as JSON."""
    if isinstance(value, bool) or value is None or isinstance(value, (int, float, str)):
        return value
    return json.dumps(value, sort_keys=True)


def _err(key: str, text: str) -> SweepError:
    return SweepError(f"{clip(key)}: {text}")


def _number(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(key, f"expected a finite number, got {quoted(v)}")
    return float(v)


def _axis(key: str, spec) -> Axis:
    where = f"axes.{key}"
    if not isinstance(key, str) or not key or any(not p.isidentifier() for p in key.split(".")):
        raise _err(f"axes.{key}", "an axis is a dotted config key such as motor.mass")
    if isinstance(spec, list):
        if not spec:
            raise _err(where, "an empty list: give at least one value")
        return Axis(key, "grid", tuple(spec))
    if not isinstance(spec, dict) or len(spec) != 1:
        raise _err(where, f"expected a list (grid) or one of {{{', '.join(RANDOM_KINDS + GRID_KINDS)}: ...}}, "
                          f"got {quoted(spec)}")
    (kind, arg), = spec.items()
    sub = f"{where}.{kind}"
    if kind in ("uniform", "loguniform", "randint"):
        if not isinstance(arg, list) or len(arg) != 2:
            raise _err(sub, f"expected [low, high], got {quoted(arg)}")
        lo, hi = _number(arg[0], sub), _number(arg[1], sub)
        if not lo < hi:
            raise _err(sub, f"expected low < high, got {quoted(arg)}")
        if kind == "loguniform" and lo <= 0:
            raise _err(sub, f"needs low > 0, got {lo:g}")
        if kind == "randint" and not (lo.is_integer() and hi.is_integer()):
            raise _err(sub, f"expected two integers, got {quoted(arg)}")
        return Axis(key, kind, (), lo, hi)
    if kind in ("choice", "grid"):
        if not isinstance(arg, list) or not arg:
            raise _err(sub, f"expected a non-empty list of values, got {quoted(arg)}")
        return Axis(key, "choice" if kind == "choice" else "grid", tuple(arg))
    if kind == "linspace":
        if not isinstance(arg, list) or len(arg) != 3:
            raise _err(sub, f"expected [low, high, count], got {quoted(arg)}")
        lo, hi = _number(arg[0], sub), _number(arg[1], sub)
        count = arg[2]
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 10000:
            raise _err(sub, f"count must be an integer in [1, 10000], got {quoted(count)}")
        return Axis(key, "grid", tuple(float(v) for v in np.linspace(lo, hi, count)))
    raise _err(where, f"unknown {quoted(kind)}; choose a list (grid) or one of "
                      f"{', '.join(RANDOM_KINDS + GRID_KINDS)}")


def load_sweep(path: str | Path, overrides=()) -> Sweep:
    path = Path(path)
    data = read_yaml_file(path, SweepError)
    if not isinstance(data, dict):
        raise SweepError(f"{path}: the top level must be a mapping with {', '.join(TOP_KEYS)}")
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise _err(str(unknown[0]), f"unknown key; allowed here: {', '.join(TOP_KEYS)}")
    base = data.get("base")
    if base is not None:
        if not isinstance(base, str) or not base:
            raise _err("base", f"expected a session file path, got {quoted(base)}")
        base_path = Path(base) if Path(base).is_absolute() else path.parent / base
        if not base_path.is_file():
            raise _err("base", f"{quoted(base)}: no such session file (relative to {clip(str(path.parent))})")
        base = str(base_path)

    def integer(key, default, lo, hi):
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _err(key, f"expected an integer in [{lo}, {hi}], got {quoted(v)}")
        return v

    samples = integer("samples", 0, 0, MAX_RUNS)
    seed = integer("seed", 1, 0, 2 ** 32 - 1)
    batch = integer("batch", 250, 1, 100_000)
    axes_data = data.get("axes") or {}
    if not isinstance(axes_data, dict):
        raise _err("axes", f"expected a mapping of dotted config keys to axes, got {quoted(axes_data)}")
    axes = [_axis(k, v) for k, v in axes_data.items()]
    if any(a.random for a in axes) and samples < 1:
        raise _err("samples", "random axes need samples >= 1")
    heatmap, metric = None, "e_rms_m"
    rep = data.get("report")
    if rep is not None:
        if not isinstance(rep, dict) or set(rep) - {"heatmap", "metric"}:
            raise _err("report", "expected {heatmap: [AXIS, AXIS], metric: NAME}")
        hm = rep.get("heatmap")
        if hm is not None:
            if not isinstance(hm, list) or len(hm) != 2 or any(h not in axes_data for h in hm) or hm[0] == hm[1]:
                raise _err("report.heatmap", f"expected two different axes of this sweep, got {quoted(hm)}")
            heatmap = (hm[0], hm[1])
        metric = rep.get("metric", metric)
        from motor_twin.batch.engine import ROW_METRICS

        if metric not in ROW_METRICS:
            raise _err("report.metric", f"{quoted(metric)}; choose one of {', '.join(ROW_METRICS)}")
    sweep = Sweep(str(path), base, tuple(overrides), samples, seed, batch, axes, heatmap, metric)
    n = max(1, samples) * len(sweep.grid())
    if n > MAX_RUNS:
        raise _err("axes", f"{n} runs; at most {MAX_RUNS} in one sweep")
    _check_values(sweep)
    digest_src = json.dumps({"base": read_utf8(Path(base)) if base else None, "set": list(overrides),
                             "axes": {a.key: [a.kind, list(map(cell, a.values)), a.lo, a.hi] for a in axes},
                             "samples": samples, "seed": seed}, sort_keys=True)
    sweep.digest = hashlib.sha256(digest_src.encode()).hexdigest()[:16]
    return sweep


def _check_values(sweep: Sweep) -> None:
    """Every grid value and both ends of every random range on top of the base session."""
    try:
        base = load_session(sweep.base, list(sweep.overrides))
    except ConfigError as exc:
        raise SweepError(f"base{' ' + clip(sweep.base) if sweep.base else ''}: {exc}") from None
    if base.axes:         # the batch engine steps one axis: the others would be dropped unseen
        raise SweepError(f"base{' ' + clip(sweep.base) if sweep.base else ''}: a session with several axes "
                         f"(axes) is not swept yet; sweep one axis's session")
    for a in sweep.axes:
        probes = a.values if a.kind in ("grid", "choice") else (a.lo, a.hi)
        if a.kind == "randint":
            probes = (int(a.lo), int(a.hi))
        for v in probes:
            try:
                sweep.session({a.key: v})
            except ConfigError as exc:
                msg = str(exc)
                if msg.startswith("--set "):
                    msg = msg[len("--set "):]
                raise SweepError(f"axes.{a.key}: value {quoted(v)}: {msg}") from None
