"""motor-twin report: one self-contained HTML page with the plots inline, PNGs on request,
and the page as a real browser (headless Chromium, where installed) shows it."""

import re

import numpy as np
import pytest

from motor_twin.cli import main
from motor_twin.telemetry import schema
from browser_helpers import browser_test, load_in_chromium
from rerun_helpers import record, short_session


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    cmp_path, run_path = d / "cmp.rrd", d / "run.rrd"
    cmp_results = record(cmp_path, short_session(), kinds=("diarc", "pid"))
    record(run_path, short_session("controller.kind=iarc"), kinds=("iarc",))
    return d, cmp_path, run_path, cmp_results


def test_the_page_is_one_file_with_every_section_and_the_runs_figures(recordings, capsys):
    d, cmp_path, run_path, results = recordings
    out = d / "report.html"
    assert main(["report", str(cmp_path), str(run_path), "-o", str(out)]) == 0
    assert "report of 3 runs written to" in capsys.readouterr().out
    page = out.read_text()
    # self-contained: nothing to fetch, nothing to run
    assert not re.search(r"""(src|href)\s*=|url\((?!#)|@import|<script|<link|<img""", page, re.I)   # url(#clip): in the page
    for section in ["Results", "Tracking error z1", "Parameter estimates", "Force", "Loop health", "Events",
                    "Sessions"]:
        assert f"<h2>{section}</h2>" in page
    # side by side: one z1 plot per run, labelled with its file when there are several
    for label in ["cmp:diarc", "cmp:pid", "run:iarc"]:
        assert f"{label}: z1 [um]" in page
    e_f = results[1].report["metrics"]["e_final_max_m"] * 1e6
    row = re.search(r"<tr><td class=\"l\">cmp:pid</td>(.*?)</tr>", page).group(1)
    assert f"<td>{e_f:.2f}</td>" in row
    assert page.count("<svg") >= 3 + 8 + 3 + 1       # z1 x3, estimates 4x2, force x3, loop health


def test_png_plots_are_written_and_show_the_run(recordings):
    from PIL import Image

    d, cmp_path, _, _ = recordings
    png = d / "png"
    assert main(["report", str(cmp_path), "-o", str(d / "r.html"), "--png", str(png)]) == 0
    names = sorted(p.name for p in png.glob("*.png"))
    assert "z1_diarc.png" in names and "z1_pid.png" in names and "error_mass.png" in names
    img = np.asarray(Image.open(png / "z1_pid.png").convert("RGB")).astype(int)
    orange = np.abs(img - np.array(schema.RUN_COLORS["pid"])).sum(axis=2) < 60
    assert orange.sum() > 200                       # the pid z1 line is drawn, in pid's colour


def test_report_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.rrd"), "-o", str(tmp_path / "r.html")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none.rrd"), "-o", str(tmp_path / "no" / "r.html")]) == 2
    assert "does not exist" in capsys.readouterr().err


@browser_test
def test_the_page_loads_in_a_real_browser_without_console_errors_and_shows_the_plots(recordings, tmp_path):
    from PIL import Image

    # the check itself can fail: a page with a script error is caught
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>console.error('boom'); nosuch();</script></body></html>")
    assert any("boom" in line for line in load_in_chromium(bad, tmp_path / "bad.png"))

    d, cmp_path, _, _ = recordings
    page = d / "browser.html"
    assert main(["report", str(cmp_path), "-o", str(page)]) == 0
    shot = tmp_path / "page.png"
    assert load_in_chromium(page, shot) == []
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    for kind in ("diarc", "pid"):                 # both runs' plots are on the screen, in their colours
        near = np.abs(img - np.array(schema.RUN_COLORS[kind])).sum(axis=2) < 60
        assert near.sum() > 500, kind
