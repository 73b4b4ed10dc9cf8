"""The health page as a real browser (headless Chromium, where installed) shows it: no
console errors, every parameter's trend drawn, the alarm marked in red; and the report of
a run that had a store, showing where its session stands against its axis."""

import copy
import re

import numpy as np

from browser_helpers import browser_test, load_in_chromium
from motor_twin.cli import main
from motor_twin.health import page as health_page
from motor_twin.health.record import Estimate, Record
from motor_twin.health.store import HealthStore

TRUE = {"mass": 2.75, "viscous": 11.25, "coulomb": 6.25, "offset": 5.0}


def _store_with_a_payload_step(path, sessions=45, step_at=40):
    rng = np.random.default_rng(3)
    with HealthStore.create_or_open(path) as store:
        for s in range(1, sessions + 1):
            vals = {k: v * (1 + 0.01 * rng.standard_normal()) for k, v in TRUE.items()}
            if s >= step_at:
                vals["mass"] += 1.0
            store.append_session([Record(
                axis="x", controller="diarc", wall_s=1e9 + s, rate_hz=2000.0, trajectory="point_to_point",
                duration_s=9.0, ended="completed", e_rms_m=5e-7, e_final_m=1e-6, speed_rms_m_s=0.68,
                speed_peak_m_s=1.0, temperature_C=30.0,
                estimates=[Estimate(k, v, 0.002 * v, True, 0.5) for k, v in vals.items()])])


def _pixels_near(img, rgb, tol=60) -> int:
    return int((np.abs(img - np.array(rgb)).sum(axis=2) < tol).sum())


@browser_test
def test_the_health_page_loads_in_a_real_browser_and_shows_trends_and_the_alarm(tmp_path):
    from PIL import Image

    store = tmp_path / "h.db"
    _store_with_a_payload_step(store)
    page = tmp_path / "health.html"
    assert main(["health", str(store), "--report", str(page)]) == 3
    shot = tmp_path / "page.png"
    assert load_in_chromium(page, shot) == []
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert _pixels_near(img, health_page.POINT) > 4 * 300          # four trends of 45 sessions, drawn
    assert _pixels_near(img, health_page.MARK, 40) > 100            # the alarm's line and circle, and its row


def _standing_section(page: str) -> str:
    start = page.index("<h2>Against its axis</h2>")
    return page[start:page.index("<h2>", start + 5)]


def test_the_report_of_a_run_with_a_store_shows_where_its_session_stands(tmp_path, capsys):
    first, store = tmp_path / "first.db", tmp_path / "h.db"
    common = ["--in-process", "--set", "duration_s=2", "--set", "health.axis=x"]
    assert main(["run", *common, "--health", str(first), "--rerun", f"save={tmp_path / 'a.rrd'}"]) == 0
    with HealthStore.open_existing(first) as s:
        (rec,) = s.records()
    # a history of 24 sessions with a moved mass 1 kg lighter: this run's session is a payload step
    rng = np.random.default_rng(5)
    with HealthStore.create_or_open(store) as s:
        for _ in range(24):
            r = copy.deepcopy(rec)
            for e in r.estimates:
                e.value = (e.value - (1.0 if e.name == "mass" else 0.0)) * (1 + 0.002 * rng.standard_normal())
            s.append_session([r])
    run = tmp_path / "run.rrd"
    assert main(["run", *common, "--health", str(store), "--rerun", f"save={run}"]) == 0
    page = tmp_path / "report.html"
    assert main(["report", str(run), "-o", str(page)]) == 0
    section = _standing_section(page.read_text())
    assert f"axis x, session 25 of 25 in {store}" in section
    rows = {m[0]: m[1:] for m in re.findall(
        r'<tr><td class="l">(\w+)</td><td>([\w ]+)</td><td>([\d-]+)</td>', section)}
    assert rows["mass"] == ("step", "25") and rows["viscous"][0] == "ok" and rows["offset"][0] == "ok"
    assert "payload or tooling" in section

    # a store that cannot be read: one line in the page, and the report is still written
    store.write_bytes(b"x" * 300)
    capsys.readouterr()
    assert main(["report", str(run), "-o", str(page)]) == 0
    section = _standing_section(page.read_text())
    assert "not a readable SQLite store" in section and "<table" not in section
    assert "report of 1 run written" in capsys.readouterr().out
    first.unlink()                                 # gone altogether: said so too
    assert main(["report", str(tmp_path / "a.rrd"), "-o", str(page)]) == 0
    assert "no such file" in _standing_section(page.read_text())


def test_the_report_of_a_run_without_a_store_has_no_standing(tmp_path):
    run = tmp_path / "run.rrd"
    assert main(["run", "--in-process", "--set", "duration_s=1", "--rerun", f"save={run}"]) == 0
    assert main(["report", str(run), "-o", str(tmp_path / "r.html")]) == 0
    assert "Against its axis" not in (tmp_path / "r.html").read_text()
