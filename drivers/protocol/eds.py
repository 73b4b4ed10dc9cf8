"""Object dictionaries from EDS files (canopen's parser), with an error type of our own.

The twin ships its EDS as package data; a drive of any other make brings its own
(``drive.eds``). A missing or unreadable file is an :class:`EdsError` whose one-line
message names the file, so the command line can report it as bad input.
"""

from __future__ import annotations

import configparser
from importlib import resources

import canopen


class EdsError(ValueError):
    """An EDS that cannot be used; the message is one line naming the file."""


def twin_eds_path() -> str:
    """The EDS shipped with the twin drive node (package data)."""
    return str(resources.files("drivers.twin").joinpath("motor_twin.eds"))


def import_eds(path: str | None, node_id: int, key: str = "drive.eds"):
    """canopen's object dictionary from the EDS at ``path`` (the twin's own when empty).

    ``key`` is the setting the path came from, named in the error message."""
    if not path:                  # the shipped EDS: a failure there is a bug, shown whole
        return canopen.import_od(twin_eds_path(), node_id)
    try:
        return canopen.import_od(path, node_id)
    except FileNotFoundError:
        raise EdsError(f"{key}: {path}: no such file") from None
    except (configparser.Error, ValueError, KeyError, UnicodeDecodeError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise EdsError(f"{key}: {path}: not a readable EDS ({first})") from None
