"""motor-twin health: states and exit codes from a store, the baseline on conditions, the
detectors' false-alarm rate, a short simulated life, the Parquet export."""

import json
import math

import numpy as np
import pytest

from motor_twin.cli import main
from motor_twin.health import detect
from motor_twin.health.record import Estimate, Record
from motor_twin.health.store import HealthStore

TRUE = {"mass": 2.75, "viscous": 11.25, "coulomb": 6.25, "offset": 5.0}


def _write_history(path, n, *, temp=lambda s: 30.0, value=None, identified=lambda s, name: True, seed=1,
                   viscous_sd=0.03):
    """n sessions of one axis: viscous 3 % session-to-session, -0.5 %/K, others 0.1 %."""
    rng = np.random.default_rng(seed)
    with HealthStore.create_or_open(path) as store:
        for s in range(1, n + 1):
            t = temp(s)
            vals = {k: v * (1 + (viscous_sd if k == "viscous" else 0.001) * rng.standard_normal()) for k, v in TRUE.items()}
            vals["viscous"] *= 1 - 0.005 * (t - 30.0)
            if value:
                vals.update(value(s, vals))
            store.append_session([Record(
                axis="x", controller="diarc", wall_s=1e9 + s, rate_hz=2000.0, trajectory="point_to_point",
                duration_s=9.0, ended="completed", e_rms_m=5e-7, e_final_m=1e-6, speed_rms_m_s=0.68,
                speed_peak_m_s=1.0, temperature_C=t,
                estimates=[Estimate(k, v, 0.001 * v, identified(s, k), 0.5) for k, v in vals.items()])])


def _health(path, *extra, capsys=None):
    rc = main(["health", str(path), "--json", str(path) + ".json", *extra])
    return rc, json.loads(open(str(path) + ".json").read())


def test_a_healthy_axis_is_ok_and_a_payload_step_is_a_mass_step_at_its_session(tmp_path):
    ok = tmp_path / "ok.db"
    _write_history(ok, 45)
    rc, out = _health(ok)
    assert rc == 0
    assert {p["state"] for p in out["histories"][0]["parameters"].values()} == {"ok"}
    assert main(["health", "--axis", "x", str(ok)]) == 0            # options before the store too
    assert main(["health", "--axis", "y", str(ok)]) == 2            # an axis the store does not hold
    step = tmp_path / "step.db"
    _write_history(step, 45, value=lambda s, v: {"mass": v["mass"] + 1.0} if s >= 40 else {})
    rc, out = _health(step)
    mass = out["histories"][0]["parameters"]["mass"]
    assert rc == 3 and mass["state"] == "step" and mass["since_session"] == 40
    assert mass["change_pct"] == pytest.approx(100 / 2.75, rel=0.02)


def test_a_viscous_drift_is_a_drift_found_within_ten_sessions(tmp_path):
    path = tmp_path / "drift.db"
    _write_history(path, 50, value=lambda s, v: {"viscous": v["viscous"] + 0.01 * 11.25 * max(0, s - 35 + 1)})
    rc, out = _health(path)
    visc = out["histories"][0]["parameters"]["viscous"]
    assert rc == 3 and visc["state"] == "drift" and 35 <= visc["since_session"] <= 45
    for n in range(36, 51):                      # the session it is first seen at
        rc, _ = _health(_truncated(path, tmp_path, n))
        if rc == 3:
            break
    assert n <= 45


def _truncated(path, tmp_path, n):
    out = tmp_path / f"cut{n}.db"
    with HealthStore.open_existing(path) as src, HealthStore.create_or_open(out) as dst:
        for r in src.records():
            if r.session <= n:
                dst.append_session([r])
    return out


def test_a_warm_season_is_not_wear_with_the_temperature_in_the_baseline(tmp_path):
    path = tmp_path / "warm.db"
    # a baseline over a whole season (20..40 C), then a long warm spell at 38..40 C: viscous
    # friction 4-5 % below the season's mean, and nothing worn
    _write_history(path, 70, viscous_sd=0.01,
                   temp=lambda s: 30.0 + 10.0 * math.sin(2 * math.pi * s / 20) if s <= 20 else 39.0 + math.sin(s))
    rc, out = _health(path)
    assert rc == 0 and out["histories"][0]["parameters"]["viscous"]["conditions"] == ["temperature_C"]
    rc, out = _health(path, "--without-conditions")
    assert rc == 3 and out["histories"][0]["parameters"]["viscous"]["state"] in ("drift", "step")


def test_a_session_that_did_not_excite_a_parameter_is_no_trend_point(tmp_path):
    path = tmp_path / "ni.db"
    # every 5th session moves one way only: its Coulomb and offset estimates are wrong, and flagged
    _write_history(path, 44, identified=lambda s, k: not (s % 5 == 0 and k in ("coulomb", "offset")),
                   value=lambda s, v: {"coulomb": 2.7, "offset": 1.3} if s % 5 == 0 else {})
    rc, out = _health(path)
    params = out["histories"][0]["parameters"]
    assert rc == 0 and params["coulomb"]["state"] == "ok" and params["coulomb"]["latest_session"] == 44
    # the baseline is the identified sessions' alone (with the one-way sessions it would be 5.5 N)
    assert params["coulomb"]["baseline"] == pytest.approx(6.25, rel=0.01)
    assert params["offset"]["baseline"] == pytest.approx(5.0, rel=0.01)
    _write_history(path, 1, identified=lambda s, k: k != "offset")     # the latest did not excite the offset
    rc, out = _health(path)
    assert out["histories"][0]["parameters"]["offset"]["state"] == "not identified"


@pytest.mark.parametrize("content, says", [(None, "no such file"), (b"", "empty"), (b"x" * 300, "not a readable")])
def test_health_of_a_store_that_is_not_one_is_one_line_exit_2(tmp_path, capsys, content, says):
    path = tmp_path / "h.db"
    if content is not None:
        path.write_bytes(content)
    rc = main(["health", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and says in err and len(err.splitlines()) == 1


def test_the_thresholds_keep_the_stated_false_alarm_rate_on_fresh_healthy_histories():
    th = detect.calibrate(20, 2)
    rate = detect.false_alarm_rate(th, histories=3000, sessions=1000, seed=11)
    # per parameter: the axis's 1 in 1000 shared among its 4 parameters; set for half of it,
    # so a sample of 3 million parameter-sessions needs no allowance
    assert rate <= 1.0 / (1000 * detect.PARAMETERS_PER_AXIS)


def test_a_short_simulated_life_finds_its_payload_step(tmp_path, capsys):
    base = tmp_path / "base.yaml"
    base.write_text("duration_s: 1.0\ntrajectory: {kind: sine, frequency_hz: 2.0, amplitude: 0.05}\n")
    life = tmp_path / "life.yaml"
    life.write_text("base: base.yaml\nsessions: 26\nseed: 2\ncontrollers: [diarc]\n"
                    "nuisance: {motor.viscous: 0.03}\ndrift:\n  - {key: motor.mass, at_session: 24, step: 1.0}\n")
    store = tmp_path / "life.db"
    assert main(["health", "simulate", str(life), "-o", str(store)]) == 0
    rc, out = _health(store, "--report", str(tmp_path / "health.html"))
    page = (tmp_path / "health.html").read_text()
    assert page.count("<svg") == 4 and "mass [kg]: step since session 24" in page and "<tr class=alarm>" in page
    (ev,) = out["life"]
    assert rc == 3 and ev["detected_session"] == 24 and ev["detected_as"] == "step" and ev["false_alarms"] == 0
    assert main(["health", "simulate", str(life), "-o", str(store)]) == 2       # never over an old store
    assert main(["health", "export", str(store), "-o", str(tmp_path / "h.parquet")]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "h.parquet")
    assert table.num_rows == 26
    for col in ("axis", "session", "wall_s", "controller", "ended", "mass", "mass_se", "mass_identified",
                "temperature_C", "speed_rms_m_s"):
        assert col in table.column_names
    assert table.schema.field("viscous").metadata[b"unit"] == b"N*s/m"
    assert table.column("mass").to_pylist()[-1] == pytest.approx(3.75, rel=0.01)
    # the batch kernel runs the estimator's online window (47) too: every DIARC record says
    assert set(table.column("mass_informed").to_pylist()) <= {True, False}


def test_a_simulated_session_gets_the_record_a_scalar_run_gets():
    """The batch kernel's final Gamma and prediction-error sums give the scalar run's
    standard errors: the same session, the same record."""
    from motor_twin.batch import kernel as K
    from motor_twin.config import load_session
    from motor_twin.health import confidence as cf
    from motor_twin.health.life import record_of, run_sessions
    from motor_twin.health.record import commanded_speed, from_run
    from motor_twin.control.trajectory import default_trajectory, session_cycles
    from motor_twin.runtime.session import run_session

    assert K.EPS_BLOCK == cf.EPS_BLOCK
    s = load_session(None, ["duration_s=2.5", "trajectory.kind=sine", "trajectory.frequency_hz=2", "motor.viscous=12"])
    tr = default_trajectory(s)
    n = session_cycles(s, tr)
    excitation = (cf.trajectory_shares(s, tr, n), *commanded_speed(tr, n, s.period_s))
    (batch,) = run_sessions([(s, "iarc")])
    assert batch[0] == "batch"
    rb = record_of(s, "iarc", batch, "a", None, n, excitation)
    rs = from_run(s, run_session(s, "iarc"), "a", wall_s=0.0)
    for eb, es in zip(rb.estimates, rs.estimates):
        assert eb.value == pytest.approx(es.value, rel=1e-6) and eb.identified == es.identified
        assert math.isfinite(es.se) and eb.se == pytest.approx(es.se, rel=0.01)
        assert (eb.informed, eb.uninformed_since_s) == (es.informed, es.uninformed_since_s)
    assert rb.e_rms_m == pytest.approx(rs.e_rms_m, rel=0.01)


def test_a_simulated_life_of_an_electrical_axis_runs_in_the_batch_engine_with_the_scalar_records(tmp_path,
                                                                                                monkeypatch):
    """The electrical motor's days run in the batch engine's derived loop (no scalar run is
    made), and each stored record is the scalar run's record of that day, every field, the
    seven parameters by name."""
    from health_records import record_of_day_differences
    from motor_twin.health.life import life_sessions, load_life, simulate_life, temperature
    from motor_twin.health.store import HealthStore
    from motor_twin.runtime import session as runtime_session

    base = tmp_path / "electrical.yaml"
    base.write_text(open("configs/electrical.yaml").read() + "duration_s: 1.5\n")
    path = tmp_path / "life.yaml"
    path.write_text("base: electrical.yaml\naxis: coil\nsessions: 2\nseed: 4\ncontrollers: [diarc, darc]\n"
                    "conditions:\n  temperature_C: {mean: 30, amplitude: 5, period_sessions: 4}\n"
                    "nuisance: {motor.viscous: 0.03}\n")
    life = load_life(path)
    real_run = runtime_session.run_session

    def no_scalar_run(session, kind):
        raise AssertionError(f"a scalar run of {kind} in a life the batch engine runs")

    monkeypatch.setattr(runtime_session, "run_session", no_scalar_run)
    simulate_life(life, tmp_path / "life.db", progress=None)
    monkeypatch.setattr(runtime_session, "run_session", real_run)
    with HealthStore.open_existing(tmp_path / "life.db") as store:
        recs = {(r.controller, r.session): r for r in store.records()}
    _, days = life_sessions(life)
    assert len(recs) == 4
    for number, day in enumerate(days, start=1):
        for kind in ("diarc", "darc"):
            rec = recs[(kind, number)]
            assert len(rec.estimates) == 7 and rec.temperature_C == temperature(life, number)
            assert record_of_day_differences(rec, day, kind, real_run(day, kind)) == [], (kind, number)


def test_a_known_temperature_coefficient_carries_a_baseline_from_spring_into_summer(tmp_path):
    path = tmp_path / "summer.db"
    # the baseline sees 24..26 C only (no slope can be learnt there); the summer runs at 38 C,
    # where viscous friction is 9 % lower
    _write_history(path, 60, viscous_sd=0.01, temp=lambda s: 25.0 + math.sin(s) if s <= 20 else 38.0 + math.sin(s))
    rc, out = _health(path, "--without-conditions")
    assert rc == 3 and out["histories"][0]["parameters"]["viscous"]["state"] in ("drift", "step")
    rc, out = _health(path, "--temperature-coefficient", "viscous=-0.005")
    assert rc == 0 and out["histories"][0]["parameters"]["viscous"]["state"] == "ok"
    assert main(["health", str(path), "--temperature-coefficient", "viscous"]) == 2


def _summer_history(path, n, seed):
    """A healthy axis into the summer, as configs/life/summer.yaml: 3 % session-to-session
    scatter, a 20-session temperature cycle of +-5 C, the hall warming 0.1 K a session."""
    _write_history(path, n, seed=seed, temp=lambda s: 25.0 + 5.0 * math.sin(2 * math.pi * s / 20) + 0.1 * (s - 1))


def test_a_summer_is_no_wear_for_the_default_detector_while_the_mean_baseline_alarms(tmp_path):
    """The slopes keep learning from sessions already judged: the baseline's 20 sessions
    alone cannot tell a warmer hall from wear (a slope held at their 20-32 C, or carried
    beyond it with its error, alarms), the slope learnt as the hall warms can."""
    for seed in (1, 2, 3):
        path = tmp_path / f"summer{seed}.db"
        _summer_history(path, 150, seed)
        rc, out = _health(path)
        viscous = out["histories"][0]["parameters"]["viscous"]
        assert rc == 0 and viscous["conditions"] == ["temperature_C"], (seed, viscous)
        rc, out = _health(path, "--without-conditions")
        # at session 150 (40 C) viscous friction is 7 % below the baseline's mean (26 C):
        # the regression predicts most of that, the mean baseline none
        t_last = 25.0 + 5.0 * math.sin(2 * math.pi * 150 / 20) + 0.1 * 149
        truth = TRUE["viscous"] * (1 - 0.005 * (t_last - 30.0))
        mean = out["histories"][0]["parameters"]["viscous"]["baseline"]
        assert abs(viscous["baseline"] - truth) < 0.5 * abs(mean - truth), (seed, viscous["baseline"], mean, truth)
        assert rc == 3 and out["histories"][0]["parameters"]["viscous"]["state"] == "drift", seed


def test_a_drift_in_the_summer_is_found_before_the_slopes_could_learn_it(tmp_path):
    """The guard lag keeps a fresh drift out of the slopes' fit until it has alarmed: a
    viscous drift of 1 % a session while the hall warms is still found within 10 sessions."""
    path = tmp_path / "drift.db"
    _write_history(path, 115, seed=4, temp=lambda s: 25.0 + 5.0 * math.sin(2 * math.pi * s / 20) + 0.1 * (s - 1),
                   value=lambda s, v: {"viscous": v["viscous"] + 0.01 * 11.25 * max(0, s - 100 + 1)})
    rc, out = _health(path)
    viscous = out["histories"][0]["parameters"]["viscous"]
    assert rc == 3 and viscous["state"] == "drift" and 95 <= viscous["since_session"] <= 110
    first = next(n for n in range(100, 116) if _health(_truncated(path, tmp_path, n))[0] == 3)
    assert first <= 110


def test_thresholds_on_a_history_s_own_slow_conditions_keep_the_rate():
    """A condition as slow as a season makes the fitted slope's error a wave in every later
    deviation; thresholds from independent conditions would alarm on it too often, the ones
    simulated on the history's own rows keep the rate on fresh healthy histories."""
    s = np.arange(1, 121)
    x = np.ones((120, 2))
    x[:, 1] = 5.0 * np.sin(2 * np.pi * s / 100.0) + 0.1 * s
    x[:, 1] -= x[:20, 1].mean()
    xb, xm = x[:20], x[20:]
    th = detect.calibrate_design(xb, xm)
    assert th.h > detect.calibrate(20, 2).h

    def rate(t):                                  # fresh healthy histories on the same rows
        z = detect.healthy_deviations(xb, xm, 4000, seed=99)
        hi, lo = detect.cusum(z)
        alarm = (np.maximum(hi, lo) > t.h) | (detect.step_statistic(z)[0] > t.c)
        first = np.where(alarm.any(axis=1), alarm.argmax(axis=1) + 1, 100)
        return alarm.any(axis=1).sum() / first.sum()

    budget = 1.0 / (1000 * detect.PARAMETERS_PER_AXIS)
    assert rate(detect.calibrate(20, 2)) > 1.5 * budget        # independent conditions: too many
    assert rate(th) <= budget


def test_a_history_s_thresholds_do_not_depend_on_what_was_judged_before():
    """The kept simulation of a history is extended session by session: the thresholds for
    its first 40 sessions are the same fresh, after its first 30, and after all 80."""
    s = np.arange(1, 101)
    x = np.ones((100, 2))
    x[:, 1] = 5.0 * np.sin(2 * np.pi * s / 20.0) + 0.1 * s
    x[:, 1] -= x[:20, 1].mean()
    xb, xm = x[:20], x[20:]
    detect._SIMULATIONS.clear()
    fresh = detect.calibrate_design(xb, xm[:40])
    detect._SIMULATIONS.clear()
    detect.calibrate_design(xb, xm[:30])
    extended = detect.calibrate_design(xb, xm[:40])
    detect._SIMULATIONS.clear()
    detect.calibrate_design(xb, xm)
    shortened = detect.calibrate_design(xb, xm[:40])
    changed = xm[:40].copy()
    changed[1:, 1] += 15.0                        # the same first session, then a hall 15 K warmer
    other = detect.calibrate_design(xb, changed)
    assert fresh == extended == shortened
    assert other.h != fresh.h or other.c != fresh.c
