"""The simulated life of an axis: N sessions of a base session, each with that day's true
plant (nuisance variation, a temperature cycle that moves friction, scheduled drifts and
steps), run for each controller and appended to a health store as a real axis's would be.

LIFE.yaml (configs/life/wear.yaml):

    base: ../default.yaml            # the session every day runs (relative to this file)
    axis: wear                       # the axis name in the store (default: the file's stem)
    sessions: 150
    seed: 3
    controllers: [diarc, iarc, darc] # one history each, the same plants
    conditions:
      temperature_C: {mean: 30, amplitude: 5, period_sessions: 20}   # trend_per_session: K a session
    temperature_coefficients: {motor.viscous: -0.005, motor.coulomb: -0.002}   # per K, relative
    nuisance: {motor.viscous: 0.03, motor.coulomb: 0.03}                        # relative sd
    drift:
      - {key: motor.viscous, from_session: 100, per_session: 0.01}   # + 1 % of the base a session
      - {key: motor.mass, at_session: 130, step: 1.0}                # + 1 kg from session 130 on
    record_temperature: true         # false: the store holds no temperature (as a site without a sensor)

Session s (1-based) has temperature T_s = mean + amplitude sin(2 pi s / period) + trend (s - 1)
and, for each key, value = base (1 + nuisance_sd n_s) (1 + coefficient (T_s - mean)) + the scheduled
changes (a drift adds per_session x base for every session from its start, a step its size
from its session on). The sessions run in the batch engine where it supports the session
(``motor_twin.batch``: the kernel, or the derived design's loop), in the
scalar loop otherwise; each gives the scalar run's record (both loops return the Gamma the
scalar run's recorder samples last; the kernel the prediction error's running sums for the
standard error, the derived loop each sample's prediction error).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motor_twin.config import CONTROLLER_KINDS, ConfigError, session_data, session_from_data, set_value
from motor_twin.config.safe_text import quoted
from motor_twin.config.yaml_file import read_yaml_file

KEYS = ("motor.mass", "motor.viscous", "motor.coulomb", "motor.offset")
TOP = ("base", "axis", "sessions", "seed", "controllers", "conditions", "temperature_coefficients", "nuisance",
       "drift", "record_temperature")
BATCH_CHUNK = 30                 # sessions run in one batch call (and appended in order)


@dataclass(frozen=True)
class Event:
    key: str
    kind: str                    # drift | step
    onset: int                   # first session it acts in
    size: float                  # drift: relative to the base per session; step: in the key's unit


@dataclass(frozen=True)
class Life:
    path: Path
    base: Path
    axis: str
    sessions: int
    seed: int
    controllers: tuple[str, ...]
    t_mean: float | None
    t_amp: float
    t_period: float
    t_trend: float               # K a session: a season coming on
    coefficients: dict
    nuisance: dict
    events: tuple[Event, ...]
    record_temperature: bool

    def with_sessions(self, n: int) -> "Life":
        if n < 1:
            raise ConfigError(f"--sessions: {n} is not a number of sessions (1 or more)")
        return dataclasses.replace(self, sessions=n)

    def with_seed(self, seed: int) -> "Life":
        return dataclasses.replace(self, seed=seed)


def _err(path, key, what) -> ConfigError:
    return ConfigError(f"{path}: {key}: {what}")


def _number(path, key, v, lo=-math.inf, hi=math.inf, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not float(v).is_integer()):
        raise _err(path, key, f"expected {'an integer' if integer else 'a number'}, got {quoted(v)}")
    if not lo <= v <= hi or not math.isfinite(v):
        raise _err(path, key, f"{v} is out of range [{lo:g}, {hi:g}]")
    return int(v) if integer else float(v)


def _keyed(path, name, value) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise _err(path, name, f"expected a mapping of {', '.join(KEYS)} to numbers, got {quoted(value)}")
    out = {}
    for k, v in value.items():
        if k not in KEYS:
            raise _err(path, f"{name}.{k}", f"not a parameter the life varies; choose from {', '.join(KEYS)}")
        out[k] = _number(path, f"{name}.{k}", v, -10.0, 10.0)
    return out


def load_life(path) -> Life:
    path = Path(path)
    data = read_yaml_file(path, ConfigError) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys")
    unknown = [k for k in data if k not in TOP]
    if unknown:
        raise _err(path, unknown[0], f"unknown key; allowed: {', '.join(TOP)}")
    if "base" not in data or not isinstance(data["base"], str):
        raise _err(path, "base", "required: the session file every day runs, e.g. ../default.yaml")
    base = (path.parent / data["base"]).resolve()
    if not base.is_file():
        raise _err(path, "base", f"{base} is not a file")
    ctrls = data.get("controllers", ["diarc", "iarc", "darc"])
    if not isinstance(ctrls, list) or not ctrls or any(c not in CONTROLLER_KINDS or c == "pid" for c in ctrls):
        raise _err(path, "controllers", f"a list of {', '.join(k for k in CONTROLLER_KINDS if k != 'pid')}, "
                                        f"got {quoted(ctrls)}")
    cond = data.get("conditions") or {}
    if not isinstance(cond, dict) or any(k != "temperature_C" for k in cond):
        raise _err(path, "conditions", "only temperature_C: {mean, amplitude, period_sessions}")
    temp = cond.get("temperature_C")
    t_mean, t_amp, t_period, t_trend = None, 0.0, 1.0, 0.0
    if temp is not None:
        if (not isinstance(temp, dict) or set(temp) - {"mean", "amplitude", "period_sessions", "trend_per_session"}
                or "mean" not in temp):
            raise _err(path, "conditions.temperature_C", "a mapping {mean, amplitude, period_sessions, "
                                                         "trend_per_session}")
        t_mean = _number(path, "conditions.temperature_C.mean", temp["mean"], -60, 300)
        t_amp = _number(path, "conditions.temperature_C.amplitude", temp.get("amplitude", 0.0), 0, 200)
        t_period = _number(path, "conditions.temperature_C.period_sessions", temp.get("period_sessions", 20), 1, 1e6)
        t_trend = _number(path, "conditions.temperature_C.trend_per_session", temp.get("trend_per_session", 0.0),
                          -10, 10)
    events = []
    for i, d in enumerate(data.get("drift") or []):
        where = f"drift[{i}]"
        if not isinstance(d, dict) or d.get("key") not in KEYS:
            raise _err(path, where, f"a mapping with key one of {', '.join(KEYS)} and from_session/per_session "
                                    f"or at_session/step")
        if set(d) == {"key", "from_session", "per_session"}:
            events.append(Event(d["key"], "drift", _number(path, f"{where}.from_session", d["from_session"], 1, 1e6, True),
                                _number(path, f"{where}.per_session", d["per_session"], -1, 1)))
        elif set(d) == {"key", "at_session", "step"}:
            events.append(Event(d["key"], "step", _number(path, f"{where}.at_session", d["at_session"], 1, 1e6, True),
                                _number(path, f"{where}.step", d["step"], -1e4, 1e4)))
        else:
            raise _err(path, where, "give key with from_session and per_session (a drift) or at_session and step")
    rec_t = data.get("record_temperature", True)
    if not isinstance(rec_t, bool):
        raise _err(path, "record_temperature", "expected true or false")
    axis = data.get("axis", path.stem)
    if not isinstance(axis, str) or not axis.strip():
        raise _err(path, "axis", "a name")
    life = Life(path, base, axis, _number(path, "sessions", data.get("sessions", 150), 1, 1e6, True),
                _number(path, "seed", data.get("seed", 1), 0, 2**32 - 1, True), tuple(ctrls), t_mean, t_amp, t_period, t_trend,
                _keyed(path, "temperature_coefficients", data.get("temperature_coefficients")),
                _keyed(path, "nuisance", data.get("nuisance")), tuple(events), rec_t)
    if life.coefficients and t_mean is None:
        raise _err(path, "temperature_coefficients", "need conditions.temperature_C to act on")
    return life


def temperature(life: Life, s: int) -> float | None:
    if life.t_mean is None:
        return None
    return life.t_mean + life.t_amp * math.sin(2.0 * math.pi * s / life.t_period) + life.t_trend * (s - 1)


def day_values(life: Life, base: dict, s: int, rng) -> dict:
    """The true parameters of session s: nuisance, temperature, scheduled changes."""
    t = temperature(life, s)
    out = {}
    for key in KEYS:
        v = base[key]
        v *= 1.0 + life.nuisance.get(key, 0.0) * rng.standard_normal()
        if t is not None:
            v *= 1.0 + life.coefficients.get(key, 0.0) * (t - life.t_mean)
        for e in life.events:
            if e.key == key and s >= e.onset:
                v += e.size * base[key] * (s - e.onset + 1) if e.kind == "drift" else e.size
        out[key] = v
    return out


def life_sessions(life: Life) -> tuple:
    """(the base session, the session of each day 1..N with that day's true plant and seed)."""
    data, base_dir = session_data(life.base)
    base_session = session_from_data(data, base_dir)
    base = {k: getattr(base_session.motor, k.split(".")[1]) for k in KEYS}
    rng = np.random.default_rng(life.seed)
    days = []
    for s in range(1, life.sessions + 1):
        values = day_values(life, base, s, rng)
        d = _deep_copy(data)
        for k, v in values.items():
            set_value(d, k, v)
        set_value(d, "seed", (life.seed * 100003 + s) % (2**32))
        try:
            days.append(session_from_data(d, base_dir))
        except ConfigError as exc:
            raise ConfigError(f"{life.path}: session {s}: {exc}") from None
    return base_session, days


def simulate_life(life: Life, store_path, progress=print) -> str:
    from motor_twin.health.confidence import trajectory_shares
    from motor_twin.health.record import commanded_speed
    from motor_twin.health.store import HealthStore, is_url, shown
    from motor_twin.control.trajectory import default_trajectory, session_cycles

    if is_url(store_path):
        with HealthStore.create_or_open(store_path) as store:
            if store.count():
                raise ConfigError(f"-o {shown(store_path)}: holds records; a simulated life goes into a new store")
    elif Path(store_path).exists():
        raise ConfigError(f"-o {store_path}: exists; a simulated life goes into a new store")
    base_session, days = life_sessions(life)
    trajectory = default_trajectory(base_session)
    n = session_cycles(base_session, trajectory)
    shares = trajectory_shares(base_session, trajectory, n)      # the same trajectory every day
    vrms, vpeak = commanded_speed(trajectory, n, base_session.period_s)
    t0 = time.perf_counter()
    with HealthStore.create_or_open(store_path) as store:
        for e in life.events:
            store.add_life_event(life.axis, e.key.split(".")[1], e.kind, e.onset, e.size)
        for a in range(0, len(days), BATCH_CHUNK):
            chunk = days[a:a + BATCH_CHUNK]
            items = [(s, k) for s in chunk for k in life.controllers]
            results = run_sessions(items)
            for j, s in enumerate(chunk):
                number = a + j + 1
                temp = temperature(life, number) if life.record_temperature else None
                recs = []
                for c, kind in enumerate(life.controllers):
                    rec = record_of(s, kind, results[j * len(life.controllers) + c], life.axis, temp, n,
                                    (shares, vrms, vpeak))
                    recs.append(rec)
                store.append_session(recs)
            if progress:
                progress(f"life {life.axis}: {min(a + BATCH_CHUNK, len(days))} of {len(days)} sessions "
                         f"x {len(life.controllers)} controllers")
    wall = time.perf_counter() - t0
    return (f"simulated {len(days)} sessions x {len(life.controllers)} controllers of {life.axis} into {shown(store_path)} "
            f"in {wall:.1f} s (motor-twin health {shown(store_path)} assesses it)")


def run_sessions(items) -> list:
    """Each (session, kind) run: ("batch", the kernel's output row) or ("derived", the derived
    loop's output: the derived design) where a compiled loop of the batch engine runs it,
    ("scalar", RunResult) otherwise (the batch engine's own outputs)."""
    from motor_twin.batch.engine import run_many
    from motor_twin.runtime.session import run_session

    raw: list = []
    run_many(items, raw=raw, scalar=run_session)
    return raw


def record_of(session, kind, result, axis, temp, n, excitation):
    """The health record of one simulated session, from the batch engine's outputs (the same
    quantities ``record.from_run`` takes from a scalar run) or from a scalar run.
    ``excitation``: (the desired trajectory's unexplained share per mechanical parameter,
    rms and peak commanded speed), what the session's trajectory excites."""
    from motor_twin.batch import kernel as K
    from motor_twin.config import PARAMETER_NAMES
    from motor_twin.health import confidence as cf
    from motor_twin.health.record import Estimate, Record, from_run, has_covariance, settled_standard_errors

    how, o = result
    if how == "scalar":
        rec = from_run(session, o, axis, temperature_C=temp, wall_s=time.time())
        rec.source = "life"
        return rec
    if how == "derived":
        # the derived design's loop: its parameters by name, Gamma at the
        # recorder's last sample and each sample's prediction error, as a scalar run leaves them
        names, theta, truth = o["names"], o["theta"], o["truth"]
        se = [math.nan] * len(names)
        if has_covariance(session, kind, n):
            se = settled_standard_errors(o["gamma"], [(0, o["eps"], o["adapting"])], n, session.period_s,
                                         len(names))
        online = o["online"]
        monitor = None if online is None else (online["informed"], online["since"], online["kappa_p"])
        e_rms, e_final = o["e_rms_m"], o["e_final_max_m"]
    else:
        names = list(PARAMETER_NAMES)
        theta, truth = o[K.O_THETA:K.O_THETA + 4], o[K.O_TRUTH:K.O_TRUTH + 4]
        se = [math.nan] * 4
        if has_covariance(session, kind, n):
            moments = cf.EpsMoments(int(o[K.O_EPS_N]), float(o[K.O_EPS_SUM]), float(o[K.O_EPS_SQ]),
                                    int(o[K.O_EPS_BLOCKS]), float(o[K.O_EPS_BLOCKSQ]))
            se = cf.standard_errors(o[K.O_GAMMA:K.O_GAMMA + 16].reshape(4, 4), moments.long_run_variance(),
                                    session.period_s, 4)
        monitor = None
        if kind in ("diarc", "iarc"):
            monitor = (o[K.O_INFORMED:K.O_INFORMED + 4], o[K.O_UNINFORMED_SINCE:K.O_UNINFORMED_SINCE + 4],
                       session.controller.estimator.kappa_p)
        e_rms, e_final = math.sqrt(o[K.O_Z1SQ] / n), float(o[K.O_EFINAL])
    informed, since = _informed_at_end(monitor, len(names))
    shares, vrms, vpeak = excitation
    flags, share_list = cf.identified_flags(names, shares), cf.share_of(names, shares)
    return Record(axis=axis, controller=kind, wall_s=time.time(), rate_hz=session.rate_hz,
                  trajectory=session.trajectory.kind, duration_s=n * session.period_s, ended="completed",
                  e_rms_m=e_rms, e_final_m=e_final, speed_rms_m_s=vrms, speed_peak_m_s=vpeak, temperature_C=temp,
                  source="life",
                  estimates=[Estimate(nm, float(theta[i]), se[i], flags[i], share_list[i], float(truth[i]),
                                      informed[i], since[i])
                             for i, nm in enumerate(names)])


def _informed_at_end(monitor, p: int) -> tuple[list, list]:
    """Per parameter, what the estimator's online monitor said at the end, as
    ``record.online_informed`` reads a report: informed unless below kappa_p, and since when
    not (None while informed); (None, None) each without a monitor (DARC)."""
    if monitor is None:
        return [None] * p, [None] * p
    values, since, kappa_p = monitor
    informed = [not float(v) < kappa_p for v in values]
    return informed, [None if ok or math.isnan(t) else float(t) for ok, t in zip(informed, since)]


_EXCITATION: dict = {}          # per trajectory: what the session excites, its speeds (one process's)


def record_of_run(session, kind, result, wall_s: float | None = None):
    """The health record of any session run in the batch engine (a sweep's run): the axis
    ``health.axis``, the temperature ``health.temperature_C``, the same record a simulated
    day gets (``record_of``); None for a controller without estimates (PID). The excitation
    depends on the trajectory alone, so runs that share one compute it once."""
    from motor_twin.health.confidence import trajectory_shares
    from motor_twin.health.record import commanded_speed
    from motor_twin.control.trajectory import default_trajectory, session_cycles

    if kind == "pid":
        return None
    m = session.motor
    key = repr((session.trajectory, session.duration_s, session.rate_hz, session.controller.estimator.min_speed,
                m.friction_shape, m.friction_velocity))
    if key not in _EXCITATION:
        if len(_EXCITATION) > 64:
            _EXCITATION.clear()
        trajectory = default_trajectory(session)
        n = session_cycles(session, trajectory)
        _EXCITATION[key] = n, (trajectory_shares(session, trajectory, n),
                               *commanded_speed(trajectory, n, session.period_s))
    n, excitation = _EXCITATION[key]
    rec = record_of(session, kind, result, session.health.axis, session.health.temperature_C, n, excitation)
    if rec is not None:
        rec.source = "sweep"
        rec.axis_name = session.health.axis
        if wall_s is not None:
            rec.wall_s = wall_s
    return rec


def _deep_copy(d):
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d
