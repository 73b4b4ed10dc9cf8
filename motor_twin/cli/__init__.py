"""The ``motor-twin`` command: parse, load the config, call a session. Nothing else.

One module a job, so that no command's change touches another's: parser.py (the arguments),
exit_codes.py (``main``: what a command raised becomes its exit code, in one place),
errors.py (UsageError, OutputError), shared.py (what several commands use), session_runs.py
(what run and compare share) and a cmd_*.py per command.

Here only the names used from outside the package (the entry point, tests)."""

from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.exit_codes import COMMANDS, EXIT_BAD_INPUT, EXIT_RUN_FAILED, main
from motor_twin.cli.parser import add_rerun_option, build_parser
from motor_twin.cli.shared import _json_safe, close_rerun, estimates_lines, format_table, open_rerun

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_RUN_FAILED", "OutputError", "UsageError", "_json_safe",
           "_missed_warning", "add_rerun_option", "build_parser", "close_rerun", "estimates_lines",
           "format_table", "main", "open_rerun"]


def __getattr__(name: str):
    # session_runs imports the whole in-process session path: only when asked for, so that a
    # sweep does not import it
    if name == "_missed_warning":
        from motor_twin.cli.session_runs import _missed_warning

        return _missed_warning
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
