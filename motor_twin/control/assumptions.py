"""What Theorem 1 assumes about a session, and whether the session meets it.

Theorem 1 of Yao's DIARC paper is a statement about the design: the true parameters lie in
the known box Omega (Assumption 1), the uncertain nonlinearity is bounded by the known
delta (Assumption 2, eq. 2), and the plant has the structure (1) the law was derived for.
A session that breaks one of these is outside the theorem: its figures are still computed
(they are what the design would guarantee), but the report says ``covered: false`` and why.

delta is the designer's (``controller.delta_N``); by default it is what the session's own
ripple and disturbances imply, so a twin session is covered whenever its disturbances are
bounded. A random (Gaussian) disturbance has no bound: it is counted at 4 sigma in that
default, only so the figures stay finite, and the session is reported as not covered.
"""

from __future__ import annotations

RANDOM_SIGMAS = 4.0        # how a Gaussian disturbance enters the default delta (figures only)


def bounded_disturbance_N(motor) -> float:
    """sup |Delta| of the ripple and the bounded disturbances (constant, step, sine), in N."""
    total = motor.ripple.amplitude + sum(h.amplitude for h in motor.ripple.harmonics)
    for d in motor.disturbances:
        if d.kind in ("constant", "step"):
            total += abs(d.value)
        elif d.kind == "sine":
            total += d.amplitude
    return total


def session_disturbance_N(motor) -> float:
    """What the session's disturbances imply for delta: the bounded ones, plus 4 sigma of each
    random one (which is unbounded; see ``theorem1_coverage``)."""
    return bounded_disturbance_N(motor) + sum(RANDOM_SIGMAS * d.amplitude for d in motor.disturbances
                                              if d.kind == "random")


def design_delta_N(session) -> float:
    """delta of Assumption 2 as the design assumes it: ``controller.delta_N``, or by default what
    the session's disturbances imply."""
    given = session.controller.delta_N
    return session_disturbance_N(session.motor) if given is None else float(given)


def _outside_box(names, lo, hi, values) -> list[str]:
    return [f"{n} {v:g} outside [{a:g}, {b:g}]" for n, a, b, v in zip(names, lo, hi, values)
            if not a <= v <= b]


def theorem1_coverage(session, order: int) -> tuple[bool, str | None]:
    """(covered, why not): whether the session meets what Theorem 1 assumes, for a design of
    order ``order`` (2: the rigid law, 3: the electrical one)."""
    from motor_twin.config import ELECTRICAL_NAMES, PARAMETER_NAMES

    m, c = session.motor, session.controller
    reasons = []
    names = PARAMETER_NAMES + (ELECTRICAL_NAMES if m.model == "electrical" and order >= 3 else ())
    lo, hi = c.bounds.as_lists(names)
    truth = list(m.true_parameters) + (list(m.true_electrical) if len(names) > 4 else [])
    out = _outside_box(names, lo, hi, truth)
    if m.payload_change is not None and not lo[0] <= m.payload_change.mass <= hi[0]:
        out.append(f"payload mass {m.payload_change.mass:g} outside [{lo[0]:g}, {hi[0]:g}]")
    if out:
        reasons.append("true parameters outside controller.bounds (Assumption 1): " + ", ".join(out))
    if any(d.kind == "random" for d in m.disturbances):
        reasons.append("a random disturbance is unbounded (Assumption 2 needs |Delta| <= delta)")
    bounded = bounded_disturbance_N(m)
    delta = design_delta_N(session)
    if bounded > delta * (1.0 + 1e-12):
        reasons.append(f"the session's disturbances reach {bounded:g} N, above the design's delta "
                       f"{delta:g} N (controller.delta_N, Assumption 2)")
    if m.friction_model == "stiction":
        reasons.append("stiction: the stick force and the Stribeck excess are not in the model (1) "
                       "the law was designed for, nor in h")
    if m.model == "electrical" and order < 3:
        reasons.append("unmodelled electrical dynamics: the rigid design (n = 2) drives a motor "
                       "with a winding (n = 3)")
    return (not reasons), ("; ".join(reasons) if reasons else None)
