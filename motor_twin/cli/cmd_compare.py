"""``motor-twin compare``: the same scenario under several controllers, one after the other."""

from __future__ import annotations

from drivers.base import DriveFault
from motor_twin.cli.errors import UsageError
from motor_twin.cli.session_runs import (_check_inputs, _check_where_it_runs, _outputs, _outputs_after, _partial,
                                         _run_one, _warn_about_gains)
from motor_twin.cli.shared import _session_from, close_rerun, open_rerun
from motor_twin.config import CONTROLLER_KINDS, check_controller_for_model, controllers_for
from motor_twin.telemetry.incomplete import IncompleteOutputs


def _parse_controllers(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in kinds if k not in CONTROLLER_KINDS]
    if bad or not kinds:
        raise UsageError(f"--controllers: {bad[0] if bad else text!r} is not a controller; "
                         f"choose from {', '.join(CONTROLLER_KINDS)}")
    twice = next((k for i, k in enumerate(kinds) if k in kinds[:i]), None)
    if twice:
        raise UsageError(f"--controllers: {twice} is given twice; each controller runs once")
    return kinds


def cmd_compare(args) -> int:
    session = _session_from(args)
    if args.controllers is None:
        kinds = list(controllers_for(session.motor.model))
    else:
        kinds = _parse_controllers(args.controllers)
        for kind in kinds:
            check_controller_for_model(kind, session.motor.model, "--controllers")
    if session.axes:
        from motor_twin.cli.axes_run import cmd_compare_axes

        return cmd_compare_axes(session, args, kinds)
    _check_where_it_runs(session, args)
    _check_inputs(session, args, kinds)
    _warn_about_gains(session)
    # one recording, one entity tree per controller: the runs overlay in the same plots
    telemetry = open_rerun(args, session, kinds, process=session.clock == "realtime")
    results = []
    incomplete = IncompleteOutputs()          # every writer of these runs notes a file it could not finish
    try:
        for kind in kinds:
            observers = [telemetry.streamer(label=kind)] if telemetry else ()
            results.append(_run_one(session, args, incomplete, kind, label=kind, observers=observers))
    except (DriveFault, KeyboardInterrupt) as exc:     # what ran is kept; the rest does not run
        _outputs_after(exc, args, results + [_partial(exc)], telemetry, session, incomplete)
        raise
    except BaseException:
        close_rerun(telemetry, incomplete)
        raise
    _outputs(args, results, telemetry, session, incomplete)    # "recording written to ..." after the table, as in run
    return 0
