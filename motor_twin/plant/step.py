"""One sample of whichever plant a session has: the step both the scalar plant and the
batch kernel call (``par[P_MODEL]`` of ``plant/layout.py`` chooses the model)."""

from __future__ import annotations

import sys

from motor_twin.plant.compile_cache import leaf
from motor_twin.plant.electrical_step import electrical_advance
from motor_twin.plant.layout import MODEL_ELECTRICAL, MODEL_STICK_SLIP, P_MODEL
from motor_twin.plant.rigid_step import rigid_advance
from motor_twin.plant.stiction_step import stick_slip_advance


@leaf
def plant_advance(state, par, ripple, steps, sines, command, dt, held):
    """Hold ``command`` for dt s and integrate the plant; ``held``: this sample's band-limited
    random disturbance, N."""
    model = par[P_MODEL]
    if model == MODEL_STICK_SLIP:
        stick_slip_advance(state, par, ripple, steps, sines, command, dt, held)
    elif model == MODEL_ELECTRICAL:
        electrical_advance(state, par, ripple, steps, sines, command, dt, held)
    else:
        rigid_advance(state, par, ripple, steps, sines, command, dt, held)


def _refresh_caches() -> None:
    # the modules by their full names: the package's __init__ imports motor.py, which
    # imports this module (importing the package here would close that circle)
    import motor_twin.plant.disturbance as disturbance
    import motor_twin.plant.electrical_step as electrical_step
    import motor_twin.plant.layout as layout
    import motor_twin.plant.rigid_step as rigid_step
    import motor_twin.plant.stiction_step as stiction_step
    import motor_twin.plant.compile_cache as compile_cache
    from motor_twin.plant.compile_cache import refresh_when_sources_change

    refresh_when_sources_change(
        "plant", [compile_cache, layout, disturbance, rigid_step, stiction_step, electrical_step, sys.modules[__name__]])


_refresh_caches()
