"""A quick sanity check of the feedback gains against the loop's sampling lag.

The z2 loop crosses over near (k2 + ks2) / M; the loop lags by about three samples (one
cycle of command delay, half a cycle of hold, half a cycle of backward difference, and
the velocity filter). Past about 1.2 rad of lag at crossover the loop rings and soon
limit-cycles (measured: the 2 kHz defaults at 1 kHz give e_rms ~400 um).
"""

from __future__ import annotations

import math

MAX_LAG_RAD = 1.2


def phase_lag_at_crossover_rad(session) -> float:
    c = session.controller
    crossover = (c.k2 + c.ks2) / session.motor.mass
    lag_s = 2.5 * session.period_s + 1.0 / (2.0 * math.pi * c.velocity_filter_hz)
    return crossover * lag_s


def gain_warning(session) -> str | None:
    """One line if the gains leave little phase margin at this rate, else None."""
    if session.controller.kind == "pid":
        return None
    lag = phase_lag_at_crossover_rad(session)
    if lag <= MAX_LAG_RAD:
        return None
    return (f"warning: controller.k2 + controller.ks2 = {session.controller.k2 + session.controller.ks2:g} "
            f"N*s/m at rate_hz {session.rate_hz:g} lags {lag:.2f} rad at crossover (> {MAX_LAG_RAD}); "
            f"expect ringing or a limit cycle -- lower the gains (see configs/1khz.yaml)")
