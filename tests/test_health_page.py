"""The health page as a real browser (headless Chromium, where installed) shows it: no
console errors, every parameter's trend drawn, the alarm marked in red."""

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
