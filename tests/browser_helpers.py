"""Headless Chromium for the page tests: find it, load a page, keep its console messages."""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest


def chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


def load_in_chromium(page: Path, shot: Path, width: int = 1400, height: int = 2400) -> list[str]:
    """Load the page in headless Chromium, screenshot it; the console messages it logged."""
    # a profile of its own: two tests (or a user's browser) never share one, and nothing is fetched
    with tempfile.TemporaryDirectory(prefix="chromium-") as profile:
        proc = subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                               "--disable-quic", "--no-first-run", "--disable-background-networking",
                               "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
                               "--enable-logging=stderr", "--v=0", "--host-resolver-rules=MAP * ~NOTFOUND",
                               f"--window-size={width},{height}", f"--screenshot={shot}", page.as_uri()],
                              capture_output=True, text=True, timeout=120)
    assert shot.exists(), proc.stderr[-2000:]
    return [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]


# both marks on a browser test: without Chromium (Debian: apt-get install chromium) it is skipped, saying so
needs_chromium = [
    pytest.mark.skipif(chromium() is None, reason="no Chromium here (Debian: apt-get install chromium); "
                                                  "the browser test needs a real browser"),
    pytest.mark.skipif(sys.platform != "linux", reason="the headless Chromium flags used are Linux ones"),
]


def browser_test(fn):
    for mark in needs_chromium:
        fn = mark(fn)
    return fn
