"""Ctrl-C and SIGTERM that never land inside a frame's read or write.

Python raises KeyboardInterrupt wherever the main thread is. Inside python-can-remote's
websocket read that left half a frame in the stream, and the quick stop after it read
garbage ("quick stop cut short (UnicodeDecodeError)", seen once in five suite runs). So
the handler looks at where the signal found the main thread: inside a bus interface's
code it only marks the interrupt, and the session loop raises it at the start of the next
cycle (``check``, one list lookup); anywhere else it raises at once, as Python does, and
so does a second signal while the first waits (a command outside the session loop, or a
bus call that blocks).
"""

from __future__ import annotations

import signal

PENDING = [False]                     # an interrupt waits for the loop (see check)
_IO = ("can_remote", "can.interfaces", "can.bus", "drivers.transport")


def _in_bus_io(frame) -> bool:
    while frame is not None:
        if frame.f_globals.get("__name__", "").startswith(_IO):
            return True
        frame = frame.f_back
    return False


def handler(signum, frame) -> None:
    if _in_bus_io(frame) and not PENDING[0]:
        PENDING[0] = True          # a second one while this waits raises at once: never stuck
        return
    PENDING[0] = False
    raise KeyboardInterrupt


def check() -> None:
    """Raise the interrupt a bus call deferred (the session loop calls this each cycle)."""
    if PENDING[0]:
        PENDING[0] = False
        raise KeyboardInterrupt


def install() -> dict | None:
    """Ctrl-C and SIGTERM through ``handler``; the previous handlers, to give back (None
    when not on the main thread: a caller's thread keeps its own)."""
    try:
        return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:
        return None


def restore(previous: dict | None) -> None:
    for sig, old in (previous or {}).items():
        signal.signal(sig, old)
    PENDING[0] = False
