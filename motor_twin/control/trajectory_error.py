"""The error of a trajectory (or an XY path) that cannot be built: its message names the key
or the file line (the command line maps it to exit code 2, one line)."""

from __future__ import annotations


class TrajectoryError(ValueError):
    """A trajectory that cannot be built (names the key or file line)."""
