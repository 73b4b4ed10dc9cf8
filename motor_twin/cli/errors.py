"""The command's own two errors. They live apart so that the parser and every command can
raise them without importing the commands (exit_codes.py maps them to an exit code)."""

from __future__ import annotations


class UsageError(Exception):
    """Bad command-line input: one line, exit code 2."""


class OutputError(Exception):
    """An output that could not be written whole: one line naming every incomplete file, exit 1."""
