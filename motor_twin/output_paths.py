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
