"""``motor-twin check``: a session file validated and its resolved values printed; with
``--drive`` also checked against the live drive, reading only. Nothing here imports Rerun:
the SDK is large and a check must not pay for it."""

from __future__ import annotations

from motor_twin.cli.shared import _hex
from motor_twin.config import ConfigError, axis_sessions, describe, load_session
from motor_twin.control.trajectory import default_trajectory


def cmd_check(args) -> int:
    session = load_session(args.session, args.overrides)
    default_trajectory(session)          # a CSV trajectory is read and checked here too
    if session.drive.eds:                # so is a drive's EDS
        from drivers.protocol.eds import import_eds

        import_eds(session.drive.eds, session.drive.node_id)
    if session.motor.model == "rigid":  # and the bus it would run on (electrical runs in-process)
        from motor_twin.runtime.bus import check_bus_use

        check_bus_use(session)
    for key, value in describe(session):
        print(f"{key:<48} {value}")
    if session.motor.model == "rigid":  # the bus time its cyclic frames take; over the limit, refused
        from motor_twin.runtime.bus_budget import refusal, session_budget

        axes = axis_sessions(session)   # every axis's node on the one bus, as a run counts them
        budget = session_budget(axes)
        for line in budget.lines():
            print(line)
        if not budget.fits:
            raise ConfigError(refusal(axes[0], budget, len(axes), axes))
    print(f"{args.session}: valid")
    if args.drive:
        _check_live_drive(session)
    return 0


def _check_live_drive(session) -> None:
    from motor_twin.runtime.bus import describe as where
    from motor_twin.runtime.scan import check_drive

    master = check_drive(session)             # a DriveFault (exit 1) names what does not fit
    f, plan = master.facts, master.plan
    ident = f.identity
    print(f"drive: node {master.node_id} on {where(session.bus)}: device type 0x{f.device_type:08X}, "
          f"as {master.eds_path} says\n"
          f"drive: vendor {_hex(ident.get('vendor id'))}, product {_hex(ident.get('product code'))}, revision "
          f"{_hex(ident.get('revision number'))}")
    modes = "not given (0x6502 missing)" if f.supported_modes is None else f"0x{f.supported_modes:08X}, CST supported"
    print(f"drive: modes {modes}; rated force 0x6076 = {f.rated_force_N:g} N")
    unit = ("not given (0x60A8 missing)" if f.metres_per_unit is None
            else f"{f.metres_per_unit:g} m = encoder.resolution")
    per_inc = "" if f.units_per_increment is None else f"; {f.units_per_increment:g} units per encoder increment"
    print(f"drive: position unit {unit}{per_inc}")
    for kind, maps in (("TPDO", plan.tpdos), ("RPDO", plan.rpdos)):
        for m in maps:
            print(f"drive: {m.name} (0x{m.cob_id:03X}, {'as the drive has it' if plan.mode == 'keep' else 'to be written'}): "
                  + ", ".join(f"0x{e.index:04X}" for e in m.entries))
    for note in f.notes + ([plan.note] if plan.note else []):
        print(f"drive: note: {note}")
    print(f"drive: node {master.node_id} fits {session.drive.eds or 'the twin EDS'}: the session can run on it")
