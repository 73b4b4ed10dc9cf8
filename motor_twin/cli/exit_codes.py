"""``main``: parse, run the command, and the one mapping from what a command raised to its
exit code and its one line on stderr (1: the run or an output failed; 2: bad input; 130:
interrupted)."""

from __future__ import annotations

import importlib
import os
import sys

from drivers.base import DriveFault, FrameKindRefused
from motor_twin.cli.cmd_sweep import cmd_sweep
from motor_twin.cli.errors import OutputError, UsageError
from motor_twin.cli.parser import build_parser
from motor_twin.config import ConfigError
from motor_twin.control.trajectory import TrajectoryError
from motor_twin.telemetry.output_paths import OutputUnwritable, output_path_problem, probe_output
from motor_twin.sweep.local_pool import WorkerLost
from motor_twin.telemetry.recorder import RecorderError

EXIT_RUN_FAILED = 1

EXIT_BAD_INPUT = 2


def _imported_when_run(module: str, name: str):
    """A command whose module is imported when it runs: a sweep then does not import the bus
    path, python-can and canopen (about half of ``motor_twin.cli``'s import time) for nothing."""
    def run(args):
        return getattr(importlib.import_module(module), name)(args)

    run.__name__ = name
    return run


COMMANDS = {command: _imported_when_run(f"motor_twin.cli.cmd_{command.replace('-', '_')}",
                                        f"cmd_{command.replace('-', '_')}")
            for command in ("report", "run", "compare", "check", "inspect", "scan", "twin-config", "drive", "health")}
COMMANDS["sweep"] = cmd_sweep


def _class_if_imported(module: str, name: str):
    """An error class of a module that is imported only by the commands that use it (None when
    it is not imported: then nothing can have raised it)."""
    mod = sys.modules.get(module)
    return getattr(mod, name, None) if mod is not None else None


def _is(exc: Exception, module: str, name: str) -> bool:
    cls = _class_if_imported(module, name)
    return cls is not None and isinstance(exc, cls)


def _bad_input_errors() -> tuple[type[Exception], ...]:
    errors: list[type[Exception]] = [ConfigError, TrajectoryError, UsageError, FrameKindRefused]
    for module, name in (("motor_twin.runtime.bus", "BusError"), ("drivers.protocol.eds", "EdsError")):
        cls = _class_if_imported(module, name)
        if cls is not None:
            errors.append(cls)
    # Only if already imported: `off` and `check` must not pay for importing Rerun.
    rs = sys.modules.get("motor_twin.telemetry.rerun_sink")
    rd = sys.modules.get("motor_twin.telemetry.recording")
    hs = sys.modules.get("motor_twin.health.store")
    if hs is not None:                   # a missing, empty, corrupt or foreign store
        errors.append(hs.StoreError)
    if rs is not None:
        errors.append(rs.TelemetryError)
    if rd is not None:
        errors.append(rd.RecordingError)
    return tuple(errors)


OUTPUT_FLAGS = ("report", "csv", "parquet", "frames")


def _check_output_paths(args) -> None:
    """Refuse an output file that cannot be written before any run starts: a session must
    not be lost to a typo in where its report goes (exit 2), nor run for nothing on a full
    or read-only file system (exit 1). Every path is checked before any is probed."""
    paths = [(flag, getattr(args, flag, None)) for flag in OUTPUT_FLAGS]
    paths = [(flag, path) for flag, path in paths if path]
    for flag, path in paths:
        problem = output_path_problem(path)
        if problem:
            raise UsageError(f"--{flag} {path}: {problem}")
    for flag, path in paths:
        probe_output(path, f"--{flag} {path}")


# Commands whose process ends at once when they succeed: every output is closed by then (the
# sweep's Parquet table is written, closed and renamed into place, its report closed, its
# health store closed, its worker processes ended), and the interpreter's teardown of numba,
# pyarrow and the rest took 0.4-1 s, most of a short sweep's fixed cost. Only as the process's
# own command (argv None): a caller of main() in-process keeps its interpreter.
ENDS_WITHOUT_TEARDOWN = frozenset({"sweep"})


def _end_process(rc: int) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


def _stdout_reader_gone() -> bool:
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):   # no poll() here, or no real stdout:
        return False                                # not provably ours, so not hidden


def main(argv: list[str] | None = None) -> int:
    # SIGTERM (a service manager, `kill`) ends a run as Ctrl-C does: the axis is stopped and
    # every output written; neither lands inside a frame's read or write (runtime.interrupts)
    from motor_twin.runtime import interrupts

    previous = interrupts.install()
    try:
        return _main(argv)
    finally:
        interrupts.restore(previous)


def _main(argv: list[str] | None) -> int:
    try:
        words = list(sys.argv[1:] if argv is None else argv)
        if words[:1] == ["health"]:         # its forms parse their own arguments (cmd_health)
            import argparse

            args = argparse.Namespace(command="health", health_args=words[1:])
        else:
            args = build_parser().parse_args(words)
        _check_output_paths(args)
        rc = COMMANDS[args.command](args)
        sys.stdout.flush()               # a closed pipe shows here, where it is handled
        if argv is None and rc == 0 and args.command in ENDS_WITHOUT_TEARDOWN:
            _end_process(rc)
        return rc
    except DriveFault as exc:
        print(f"motor-twin: drive: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except WorkerLost as exc:            # a sweep's worker was killed: its finished batches are kept
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except OutputError as exc:           # a full disk: the input was fine, the outputs are not whole
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except OutputUnwritable as exc:      # full or read-only before the start: nothing ran
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except RecorderError as exc:         # the run's own store (TMPDIR) failed: its report cannot be built
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except BrokenPipeError:              # `motor-twin check ... | head`: the reader left
        if not _stdout_reader_gone():
            raise                        # a broken pipe elsewhere (a bus, a socket) is not ours to hide
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())   # no second error when Python flushes stdout
        return 1
    except Exception as exc:
        if _is(exc, "motor_twin.runtime.bus", "BusLost"):   # the bus failed mid-run: the run failed,
            print(f"motor-twin: {exc}", file=sys.stderr)     # the input was fine
            return EXIT_RUN_FAILED
        if not isinstance(exc, _bad_input_errors()):
            raise
        print(f"motor-twin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("motor-twin: interrupted", file=sys.stderr)
        return 130
