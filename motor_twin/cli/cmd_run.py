"""``motor-twin run``: one drive session."""

from __future__ import annotations

from drivers.base import DriveFault
from motor_twin.cli.errors import UsageError
from motor_twin.cli.session_runs import (_check_inputs, _check_where_it_runs, _outputs, _outputs_after, _partial,
                                         _run_one, _warn_about_gains)
from motor_twin.cli.shared import _session_from, close_rerun, open_rerun
from motor_twin.telemetry.incomplete import IncompleteOutputs


def cmd_run(args) -> int:
    session = _session_from(args, [f"controller.kind={args.controller}"] if args.controller else [])
    if session.axes:
        from motor_twin.cli.axes_run import cmd_run_axes

        return cmd_run_axes(session, args)
    if args.frames and args.in_process:
        raise UsageError("--frames needs the bus; drop --in-process")
    _check_where_it_runs(session, args)
    _check_inputs(session, args, [session.controller.kind])
    _warn_about_gains(session)
    # realtime: Rerun's encoding would hold the GIL for ms in the loop's process; a child does it
    telemetry = open_rerun(args, session, [session.controller.kind], process=session.clock == "realtime")
    incomplete = IncompleteOutputs()          # every writer of this run notes a file it could not finish
    try:
        result = _run_one(session, args, incomplete, observers=[telemetry.streamer()] if telemetry else (),
                          frames=args.frames)
    except (DriveFault, KeyboardInterrupt) as exc:
        _outputs_after(exc, args, [_partial(exc)], telemetry, session, incomplete)
        raise
    except BaseException:
        close_rerun(telemetry, incomplete)
        raise
    _outputs(args, [result], telemetry, session, incomplete)
    return 0
