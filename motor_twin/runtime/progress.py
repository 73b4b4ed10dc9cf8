"""A progress line for long runs, drawn by a background thread (never by the loop)."""

from __future__ import annotations

import sys
import threading
import time


class Progress:
    """Shows ``label  k/N cycles`` on a terminal's stderr every ``interval_s`` while active."""

    def __init__(self, label: str, recorder, total: int, interval_s: float = 0.5, stream=None):
        self._label = label
        self._rec = recorder
        self._total = max(total, 1)
        self._interval = interval_s
        self._stream = stream or sys.stderr
        self._stop = threading.Event()
        self._thread = None
        self.enabled = bool(getattr(self._stream, "isatty", lambda: False)())

    def __enter__(self):
        if self.enabled:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._stream.write("\r\033[K")
            self._stream.flush()

    def _run(self):
        start = time.monotonic()
        while not self._stop.wait(self._interval):
            k = self._rec.count
            pct = 100.0 * k / self._total
            rate = k / max(time.monotonic() - start, 1e-9)
            eta = (self._total - k) / rate if rate > 0 else 0.0
            self._stream.write(f"\r{self._label}: {pct:5.1f} %  ({k}/{self._total} cycles, "
                               f"~{eta:.0f} s left)\033[K")
            self._stream.flush()
