"""The rules that tie several keys of a session together: Yao's DIARC paper's Assumption 1
(each bound holds the nominal value and the initial estimate), a positive definite Gamma, the
filters below Nyquist, stiction's breakaway force, the electrical drive's voltage, and the values
the drive's objects must hold (drive_ranges.py)."""

from __future__ import annotations

import functools
import math

from motor_twin.config.drive_ranges import check_drive_objects
from motor_twin.config.errors import ConfigError
from motor_twin.config.rerun_modes import parse_rerun_modes
from motor_twin.config.safe_text import quoted
from motor_twin.config.schema import ELECTRICAL_NAMES, PARAMETER_NAMES, Health, Session, controllers_for


PATH_START_TOLERANCE_M = 1e-9        # how far from (0, 0) a path may start: round-off, not a jump


def check_controller_for_model(kind: str, model: str, key: str = "controller.kind") -> None:
    if kind not in controllers_for(model):
        raise ConfigError(f"{key}: {kind} drives a force, not a voltage; with motor.model {model} "
                          f"choose from {', '.join(controllers_for(model))}")


def check_consistency(s: Session) -> None:
    """Rules that tie several keys together (paper Assumption 1, positive definite Gamma...)."""
    c = s.controller
    lows, highs = c.bounds.as_lists()
    _check_parameter_box(PARAMETER_NAMES, lows, highs, c.initial.as_list(), s.motor.true_parameters,
                         s.motor.within_bounds)
    if lows[0] <= 0:
        raise ConfigError(f"controller.bounds.mass: lower bound must be > 0 (a known-sign input "
                          f"gain, Assumption 1), got {lows[0]:g}")
    if s.motor.friction_model == "stiction":
        if s.motor.static_friction < s.motor.coulomb:
            raise ConfigError(f"motor.static_friction: {s.motor.static_friction:g} N is below motor.coulomb "
                              f"{s.motor.coulomb:g} N (stiction: the breakaway force is at least the "
                              f"sliding friction)")
        if s.motor.model != "rigid":
            raise ConfigError("motor.friction_model: stiction is built for motor.model rigid only")
    if s.motor.model == "electrical":
        _check_electrical(s)
        check_controller_for_model(c.kind, s.motor.model)
    e = c.estimator
    if not e.rho1 < e.rho0 < e.rho_max:
        raise ConfigError(f"controller.estimator: need rho1 < rho0 < rho_max (eq. 42-44), got "
                          f"{e.rho1:g}, {e.rho0:g}, {e.rho_max:g}")
    gamma_matrix(e.gamma, "controller.estimator.gamma")
    gamma_matrix(c.darc_gamma, "controller.darc_gamma")
    nyquist = s.rate_hz / 2.0
    if e.filter_hz >= nyquist:
        raise ConfigError(f"controller.estimator.filter_hz: {e.filter_hz:g} Hz must be below the "
                          f"Nyquist frequency {nyquist:g} Hz")
    if s.motor.payload_change is not None:
        m = s.motor.payload_change.mass
        if s.motor.within_bounds and not lows[0] <= m <= highs[0]:
            raise ConfigError(f"motor.payload_change.mass: {m:g} kg lies outside controller.bounds.mass "
                              f"[{lows[0]:g}, {highs[0]:g}] (paper Assumption 1)")
    if s.bus.fd and s.bus.data_bitrate < s.bus.bitrate:
        raise ConfigError(f"bus.data_bitrate: {s.bus.data_bitrate} bit/s is below bus.bitrate {s.bus.bitrate} "
                          f"bit/s; the CAN FD data phase runs at least as fast as the arbitration phase")
    check_drive_objects(s)     # values the drive's objects hold: increments, mN, per mille, us
    t = s.trajectory
    if t.kind == "multisine" and len(t.frequencies_hz) != len(t.amplitudes):
        raise ConfigError(f"trajectory.amplitudes: {len(t.amplitudes)} values for "
                          f"{len(t.frequencies_hz)} trajectory.frequencies_hz; give one each")
    if t.kind == "csv" and not t.file:
        raise ConfigError("trajectory.file: required when trajectory.kind is csv")
    if t.kind == "path":
        if t.path is None:
            raise ConfigError("trajectory.path: required when trajectory.kind is path (an XY path: its kind "
                              "and that kind's keys)")
        check_path(t.path, "trajectory.path")
    parse_rerun_modes(s.telemetry.rerun, "telemetry.rerun")
    _check_health(s.health)


def check_path(p, key: str) -> None:
    """An XY path (``path``, or ``trajectory.path`` of one axis) that the axes can start on."""
    for name in ("center_m", "end_m"):
        value = getattr(p, name)
        if len(value) != 2:
            raise ConfigError(f"{key}.{name}: expected [x, y] in m, got {quoted(list(value))}")
    if p.kind == "circle":
        a = math.radians(p.start_angle_deg)
        x0 = p.center_m[0] + p.radius_m * math.cos(a)
        y0 = p.center_m[1] + p.radius_m * math.sin(a)
        if math.hypot(x0, y0) > PATH_START_TOLERANCE_M + 1e-12 * p.radius_m:
            cx, cy = -p.radius_m * math.cos(a), -p.radius_m * math.sin(a)
            raise ConfigError(f"{key}.center_m: the circle starts at ({_m(x0)}, {_m(y0)}) m, but the axes start "
                              f"at rest at (0, 0); with radius_m {p.radius_m:g} and start_angle_deg "
                              f"{p.start_angle_deg:g} the centre is [{_m(cx)}, {_m(cy)}]")
    if p.kind == "line" and math.hypot(*p.end_m) == 0.0:
        raise ConfigError(f"{key}.end_m: the line goes from (0, 0) to end_m; give a point other than (0, 0)")
    if p.kind == "csv" and not p.file:
        raise ConfigError(f"{key}.file: required when path.kind is csv (columns t_s,x_m,y_m)")


def _m(value: float) -> str:
    """A coordinate in m for a message: round-off below a nanometre shown as 0."""
    return f"{round(value, 9) + 0.0:.6g}"


def _check_health(h: Health) -> None:
    """An axis name is a key a person reads and types again (``health --axis``); a
    temperature object is an address the master can ask for."""
    if h.axis and (h.axis != h.axis.strip() or not h.axis.isprintable()):
        raise ConfigError(f"health.axis: {quoted(h.axis)}: a name of printable characters without leading "
                          f"or trailing spaces, e.g. x-axis")
    if h.temperature_object:
        address = h.temperature_address
        if address is None or address[0] < 0x1000 or address[1] > 255:
            raise ConfigError(f"health.temperature_object: {quoted(h.temperature_object)}: expected a drive "
                              f"object as 0xINDEX:SUB (index 0x1000-0xFFFF in hex, subindex 0-255), e.g. 0x2100:0")


def _check_parameter_box(names, lows, highs, initials, nominals, nominal_inside: bool = True) -> None:
    """Assumption 1: each bound is an interval holding the nominal value and the initial estimate
    (the nominal value only when ``nominal_inside``: motor.within_bounds)."""
    for name, lo, hi, init, true in zip(names, lows, highs, initials, nominals):
        if not lo < hi:
            raise ConfigError(f"controller.bounds.{name}: expected [min, max] with min < max, got [{lo:g}, {hi:g}]")
        if nominal_inside and not lo <= true <= hi:
            raise ConfigError(f"controller.bounds.{name}: [{lo:g}, {hi:g}] does not contain the "
                              f"nominal motor.{name} {true:g} (paper Assumption 1)")
        if not lo <= init <= hi:
            raise ConfigError(f"controller.initial.{name}: {init:g} lies outside "
                              f"controller.bounds.{name} [{lo:g}, {hi:g}]")


def _check_electrical(s: Session) -> None:
    """Assumption 1 for L, R, Ke, and a drive able to push its rated current."""
    c, m = s.controller, s.motor
    lows, highs = c.bounds.as_lists(ELECTRICAL_NAMES)
    _check_parameter_box(ELECTRICAL_NAMES, lows, highs, c.initial.as_list(ELECTRICAL_NAMES),
                         m.true_electrical)
    if lows[0] <= 0:
        raise ConfigError(f"controller.bounds.inductance: lower bound must be > 0 (a known-sign "
                          f"gain of the current channel, Assumption 1), got {lows[0]:g}")
    stall_V = m.resistance * m.force_limit / m.force_constant
    if m.voltage_limit <= stall_V:
        raise ConfigError(f"motor.voltage_limit: {m.voltage_limit:g} V cannot drive the rated current "
                          f"motor.force_limit / motor.force_constant = {m.force_limit / m.force_constant:g} A "
                          f"through motor.resistance ({stall_V:g} V needed)")
    if len(c.estimator.gamma_electrical) != 3:
        raise ConfigError(f"controller.estimator.gamma_electrical: give 3 diagonal entries (L, R, Ke), "
                          f"got {len(c.estimator.gamma_electrical)}")
    if len(c.darc_gamma_electrical) != 3:
        raise ConfigError(f"controller.darc_gamma_electrical: give 3 diagonal entries (L, R, Ke), "
                          f"got {len(c.darc_gamma_electrical)}")
    if any(g <= 0 for g in c.estimator.gamma_electrical + c.darc_gamma_electrical):
        raise ConfigError("controller.estimator.gamma_electrical / controller.darc_gamma_electrical: "
                          "entries must be > 0 (positive definite Gamma)")


def gamma_matrix(values: tuple[float, ...], path: str) -> list[list[float]]:
    """Gamma as a p x p matrix from p diagonal entries or p*p row-major entries; must be SPD."""
    p = len(PARAMETER_NAMES)
    if len(values) == p:
        g = [[values[i] if i == j else 0.0 for j in range(p)] for i in range(p)]
    elif len(values) == p * p:
        g = [list(values[i * p:(i + 1) * p]) for i in range(p)]
    else:
        raise ConfigError(f"{path}: give {p} diagonal entries or {p * p} matrix entries, got {len(values)}")
    if not _symmetric_positive_definite(tuple(map(tuple, g))):
        raise ConfigError(f"{path}: must be symmetric positive definite, got {quoted(list(values))}")
    return g


@functools.lru_cache(maxsize=256)
def _symmetric_positive_definite(rows: tuple[tuple[float, ...], ...]) -> bool:
    # cached: every session of a sweep checks the same few matrices, several times each, and
    # numpy's checks cost more than the rest of building a session
    import numpy as np

    arr = np.array(rows)
    return bool(np.allclose(arr, arr.T) and np.linalg.eigvalsh(arr).min() > 0)
