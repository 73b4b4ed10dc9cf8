"""Whether a path can take an output file (report, export, frame log, recording).

Checked before a session runs, by the CLI flags and by Rerun's ``save=``: a run must not be
lost to a typo in where its results go.
"""

from __future__ import annotations

import os
from pathlib import Path


def output_path_problem(path: str) -> str | None:
    """Why ``path`` cannot be written as an output file, or None."""
    p = Path(path)
    parent = p.resolve().parent
    if p.is_dir():
        return "is a directory; give a file name"
    if not parent.is_dir():
        return f"{parent} is not a directory" if parent.exists() else f"directory {parent} does not exist"
    if not os.access(p if p.exists() else parent, os.W_OK):
        return "not writable here"
    return None


# ---- outputs that could not be written whole (a full disk, a failed write) --------------
# Writers far from the command line (the frame log's listener, the recorder's store) note a
# failure here instead of raising through the run; the command reports them all in one line
# once every output was tried, so one full file system does not hide what else was lost.

_INCOMPLETE: list[tuple[str, str]] = []      # (path, why), in the order they failed


def note_incomplete(path: str, why: str) -> None:
    if all(p != path for p, _ in _INCOMPLETE):
        _INCOMPLETE.append((str(path), why))


def take_incomplete() -> list[tuple[str, str]]:
    """The outputs noted since the last call (and forget them)."""
    out = list(_INCOMPLETE)
    _INCOMPLETE.clear()
    return out


def incomplete_text(failed: list[tuple[str, str]]) -> str:
    """One line: why the first write failed, then every file that is incomplete."""
    return (f"writing the outputs failed ({failed[0][1]}); incomplete: "
            + ", ".join(p for p, _ in failed))


RRD_FOOTER = b"RRF2FOOT"     # how a Rerun .rrd file (0.2x-0.4x) ends: footer magic, then a 4-byte version


def rrd_complete(path: str) -> bool:
    """Whether a recording ends with Rerun's footer (a file cut short by a full disk does not)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            if size < len(RRD_FOOTER) + 4:
                return False
            f.seek(size - len(RRD_FOOTER) - 4)
            return f.read(len(RRD_FOOTER)) == RRD_FOOTER
    except OSError:
        return False
