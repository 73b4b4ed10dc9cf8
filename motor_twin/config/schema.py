"""The session schema: every key a user can write, as a field of a frozen dataclass in SI
units, with its allowed range, unit and one-line meaning.

The dotted path of a field (``motor.ripple.amplitude``) is the name used in error messages and
in ``--set``; convert.py checks each value against its field, checks.py the rules between fields.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

MAX_STRING = 256        # characters of a string setting (a bus channel, an interface name, ...)
MAX_PATH = 4096         # characters of a file path setting (PATH_MAX on Linux)


def _spec(default: Any = dataclasses.MISSING, *, lo: float | None = None, hi: float | None = None,
          lo_open: bool = False, choices: tuple | None = None, unit: str = "", doc: str = "",
          factory: Any = dataclasses.MISSING, max_len: int = MAX_STRING, expect: str = ""):
    """A dataclass field with its allowed range, unit and one-line meaning; a string field
    (or a list of strings) holds at most ``max_len`` characters."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "unit": unit, "doc": doc,
            "max_len": max_len, "expect": expect}
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- motor

@dataclass(frozen=True)
class Harmonic:
    order: int = _spec(1, lo=1, hi=50, doc="multiple of the fundamental spatial frequency")
    amplitude: float = _spec(0.0, lo=0.0, hi=1e4, unit="N")
    phase: float = _spec(0.0, lo=-10.0, hi=10.0, unit="rad")


@dataclass(frozen=True)
class Ripple:
    """Position-periodic force ripple / cogging: sum of a sin(2 pi order x / period + phase)."""
    amplitude: float = _spec(0.0, lo=0.0, hi=1e4, unit="N", doc="fundamental amplitude")
    period: float = _spec(0.06, lo=1e-4, hi=10.0, lo_open=True, unit="m")
    harmonics: tuple[Harmonic, ...] = _spec(factory=tuple, doc="extra harmonics")


@dataclass(frozen=True)
class Disturbance:
    """One additive force disturbance d(t)."""
    kind: str = _spec("constant", choices=("constant", "step", "sine", "random"))
    value: float = _spec(0.0, lo=-1e5, hi=1e5, unit="N", doc="constant or step size")
    at_s: float = _spec(0.0, lo=0.0, hi=1e6, unit="s", doc="step time")
    amplitude: float = _spec(0.0, lo=0.0, hi=1e5, unit="N", doc="sine amplitude / random rms")
    frequency_hz: float = _spec(1.0, lo=0.0, hi=1e4, unit="Hz", doc="sine frequency")
    phase: float = _spec(0.0, lo=-10.0, hi=10.0, unit="rad")
    bandwidth_hz: float = _spec(10.0, lo=0.0, hi=1e4, lo_open=True, unit="Hz",
                                doc="random: first-order band limit")


# the keys each kind of disturbance reads; a key it ignores is refused (a likely slip)
DISTURBANCE_KEYS = {"constant": ("value",), "step": ("value", "at_s"),
                    "sine": ("amplitude", "frequency_hz", "phase"), "random": ("amplitude", "bandwidth_hz")}


@dataclass(frozen=True)
class PayloadChange:
    at_s: float = _spec(1e9, lo=0.0, hi=1e9, unit="s", doc="when the moving mass changes")
    mass: float = _spec(2.75, lo=0.0, hi=1e4, lo_open=True, unit="kg", doc="new moving mass")


@dataclass(frozen=True)
class Motor:
    """True parameters of the twin; for a real drive, the nominal model."""
    model: str = _spec("rigid", choices=("rigid", "electrical"),
                       doc="rigid: force input (n = 2); electrical: voltage input, L di/dt = u - R i - Ke v (n = 3)")
    mass: float = _spec(2.75, lo=0.0, hi=1e4, lo_open=True, unit="kg")
    viscous: float = _spec(11.25, lo=0.0, hi=1e5, unit="N*s/m")
    coulomb: float = _spec(6.25, lo=0.0, hi=1e5, unit="N")
    offset: float = _spec(5.0, lo=-1e5, hi=1e5, unit="N", doc="constant force dn")
    force_limit: float = _spec(500.0, lo=0.0, hi=1e6, lo_open=True, unit="N")
    friction_shape: str = _spec("tanh", choices=("tanh", "atan"),
                               doc="smooth sign Sf of the controller's model (and of the smooth plant)")
    friction_velocity: float = _spec(1e-3, lo=0.0, hi=1.0, lo_open=True, unit="m/s",
                                     doc="velocity scale of Sf: tanh(v/scale)")
    # the plant's friction; friction_shape / friction_velocity stay the controller's model
    friction_model: str = _spec("smooth", choices=("smooth", "stiction"),
                                doc="the twin's friction: smooth = coulomb x Sf (the controller's "
                                    "model); stiction = sticks at rest below static_friction "
                                    "(Karnopp), Stribeck curve from static_friction to coulomb")
    static_friction: float = _spec(9.0, lo=0.0, hi=1e5, unit="N",
                                   doc="stiction: breakaway force Fs, >= motor.coulomb")
    stribeck_velocity: float = _spec(0.01, lo=0.0, hi=1.0, lo_open=True, unit="m/s",
                                     doc="stiction: friction falls from static_friction to coulomb "
                                         "as exp(-(v/stribeck_velocity)^2)")
    ripple: Ripple = _spec(factory=Ripple)
    disturbances: tuple[Disturbance, ...] = _spec(factory=tuple)
    payload_change: PayloadChange | None = _spec(None)
    substeps: int = _spec(2, lo=1, hi=1000, doc="RK4 steps per control sample (2: ~5 nm from solve_ivp)")
    within_bounds: bool = _spec(True, doc="Assumption 1: mass, viscous, coulomb, offset lie in controller.bounds "
                                          "(checked); false: a robustness study puts them outside on purpose "
                                          "(the estimates stay inside, by projection)")
    # electrical model only (motor.model: electrical)
    inductance: float = _spec(4e-3, lo=0.0, hi=10.0, lo_open=True, unit="H", doc="winding inductance L")
    resistance: float = _spec(4.0, lo=0.0, hi=1e4, lo_open=True, unit="Ohm", doc="winding resistance R")
    back_emf: float = _spec(50.0, lo=0.0, hi=1e5, lo_open=True, unit="V*s/m", doc="back-EMF constant Ke")
    force_constant: float = _spec(50.0, lo=0.0, hi=1e5, lo_open=True, unit="N/A",
                                  doc="force constant Kf (known to the controller)")
    voltage_limit: float = _spec(300.0, lo=0.0, hi=1e5, lo_open=True, unit="V", doc="drive output voltage limit")
    current_resolution: float = _spec(1e-3, lo=0.0, hi=10.0, unit="A",
                                      doc="current sensor quantization step (0: exact)")

    @property
    def true_parameters(self) -> tuple[float, float, float, float]:
        return (self.mass, self.viscous, self.coulomb, self.offset)

    @property
    def true_electrical(self) -> tuple[float, float, float]:
        return (self.inductance, self.resistance, self.back_emf)


@dataclass(frozen=True)
class Encoder:
    resolution: float = _spec(1e-6, lo=0.0, hi=1e-2, lo_open=True, unit="m")


# --------------------------------------------------------------------------- controller

PARAMETER_NAMES = ("mass", "viscous", "coulomb", "offset")
CONTROLLER_KINDS = ("diarc", "iarc", "darc", "pid")   # the designs, in the order a comparison shows them
COMPENSATION_FORMS = ("desired", "desired_velocity", "state")   # controller.compensation (control/diarc.py)


def controllers_for(model: str) -> tuple[str, ...]:
    """The controllers that can drive ``motor.model``: PID drives a force, not a voltage."""
    return tuple(k for k in CONTROLLER_KINDS if not (model == "electrical" and k == "pid"))


ELECTRICAL_NAMES = ("inductance", "resistance", "back_emf")   # estimated when motor.model is electrical


@dataclass(frozen=True)
class Bounds:
    """Known bounds of the physical parameters (paper Assumption 1)."""
    mass: tuple[float, float] = _spec((1.25, 4.25), unit="kg")
    viscous: tuple[float, float] = _spec((5.0, 17.5), unit="N*s/m")
    coulomb: tuple[float, float] = _spec((2.5, 10.0), unit="N")
    offset: tuple[float, float] = _spec((-50.0, 50.0), unit="N")
    inductance: tuple[float, float] = _spec((2e-3, 8e-3), unit="H")
    resistance: tuple[float, float] = _spec((2.0, 8.0), unit="Ohm")
    back_emf: tuple[float, float] = _spec((25.0, 75.0), unit="V*s/m")

    def as_lists(self, names: tuple[str, ...] = PARAMETER_NAMES) -> tuple[list[float], list[float]]:
        pairs = [getattr(self, n) for n in names]
        return [p[0] for p in pairs], [p[1] for p in pairs]


@dataclass(frozen=True)
class Initial:
    """Initial parameter estimates (must lie inside the bounds)."""
    mass: float = _spec(2.0, unit="kg")
    viscous: float = _spec(8.0, unit="N*s/m")
    coulomb: float = _spec(4.0, unit="N")
    offset: float = _spec(0.0, unit="N")
    inductance: float = _spec(3e-3, unit="H")
    resistance: float = _spec(3.0, unit="Ohm")
    back_emf: float = _spec(40.0, unit="V*s/m")

    def as_list(self, names: tuple[str, ...] = PARAMETER_NAMES) -> list[float]:
        return [getattr(self, n) for n in names]


@dataclass(frozen=True)
class Estimator:
    """Indirect estimator of section 3.3 (used by DIARC and IARC)."""
    kind: str = _spec("least_squares", choices=("least_squares", "gradient"))
    filter_hz: float = _spec(20.0, lo=0.1, hi=1e4, unit="Hz",
                             doc="bandwidth of the regressor filters (34)")
    forgetting: float = _spec(1.0, lo=0.0, hi=1e3, unit="1/s", doc="alpha of eq. (42)")
    rho0: float = _spec(100.0, lo=0.0, hi=1e12, lo_open=True, doc="Gamma reset value, eq. (42)")
    rho1: float = _spec(1e-3, lo=0.0, hi=1e12, lo_open=True, doc="Gamma lower limit, eq. (42)")
    rho_max: float = _spec(1e4, lo=0.0, hi=1e12, lo_open=True, doc="Gamma upper limit, eq. (44)")
    gamma: tuple[float, ...] = _spec((2.0, 20.0, 20.0, 200.0),
                                     doc="gradient: diagonal Gamma (41), or full p x p rows")
    gamma_electrical: tuple[float, ...] = _spec((1e-6, 20.0, 100.0),
                                                doc="gradient, electrical motor: diagonal Gamma of L, R, Ke")
    rate_limit: float = _spec(1e3, lo=0.0, hi=1e12, lo_open=True,
                              doc="theta_dot_M of eq. (4), norm of the parameter rate")
    min_speed: float = _spec(0.02, lo=0.0, hi=100.0, unit="m/s",
                             doc="excitation gate: no update below this filtered speed")
    pe_window_s: float = _spec(2.0, lo=0.0, hi=1e5, lo_open=True, unit="s",
                               doc="T of the persistent-excitation condition (47): sliding windows "
                                   "of this length, starting every T/10")
    kappa_p: float = _spec(0.1, lo=0.0, hi=1e12, lo_open=True, unit="N^2*s",
                           doc="kappa_p of (47) on the regressor scaled by the bounds' widths: a "
                               "window is exciting when every box-width parameter error leaves "
                               "at least this prediction-error energy in it")


@dataclass(frozen=True)
class Controller:
    kind: str = _spec("diarc", choices=CONTROLLER_KINDS)
    design: str = _spec("hand", choices=("hand", "general"),
                        doc="hand: the hand-written n = 2 law; general: derived from the declaration "
                            "(always used for motor.model electrical)")
    compensation: str = _spec("desired_velocity", choices=COMPENSATION_FORMS,
                              doc="where the model compensation's regressors are evaluated (default "
                                  "desired_velocity: full desired compensation tracks 12x worse on the "
                                  "electrical motor and 7 % worse on the default session, "
                                  "docs/theorems.md); desired = "
                                  "every row on the desired trajectory, [x1d'', x1d', Sf(x1d'), -1] "
                                  "(Yao's desired compensation); desired_velocity = the velocity rows "
                                  "(B, A_f) at x1d', the inertia row on the measured z1' "
                                  "(x1d'' - k1 z1'); state = on the measured states, the literal "
                                  "form of eq. (20)")
    k1: float = _spec(300.0, lo=0.0, hi=1e5, lo_open=True, unit="1/s",
                      doc="z2 = dz1/dt + k1 z1")
    k2: float = _spec(1000.0, lo=0.0, hi=1e7, lo_open=True, unit="N*s/m", doc="k_s1 of eq. (20)")
    ks2: float = _spec(500.0, lo=0.0, hi=1e7, unit="N*s/m",
                       doc="robust gain k_s2 of eq. (20); the attenuation it buys is reported")
    gamma_d: float = _spec(2.5e5, lo=0.0, hi=1e9, unit="N/(m/s)/s",
                           doc="fast adaptation rate of dc_hat, eq. (21)")
    dc_max: float = _spec(50.0, lo=0.0, hi=1e6, unit="N", doc="projection bound d_cM of eq. (21)")
    delta_N: float | None = _spec(None, lo=0.0, hi=1e6, unit="N",
                                  doc="the design's bound delta on the uncertain nonlinearity, "
                                      "|Delta| <= delta (Assumption 2), used by Theorem 1; default: "
                                      "what the session's own ripple and disturbances imply")
    k3: float = _spec(2.0, lo=0.0, hi=1e5, lo_open=True, unit="V/A",
                      doc="electrical: k_3s1 of eq. (20), current-error feedback")
    ks3: float = _spec(1.0, lo=0.0, hi=1e5, unit="V/A", doc="electrical: robust gain k_3s2")
    gamma_d3: float = _spec(3e3, lo=0.0, hi=1e9, unit="V/A/s", doc="electrical: fast adaptation rate, eq. (21)")
    dc3_max: float = _spec(20.0, lo=0.0, hi=1e5, unit="V", doc="electrical: bound d_c3M of eq. (21)")
    darc_gamma_electrical: tuple[float, ...] = _spec((1e-6, 20.0, 100.0),
                                                     doc="DARC, electrical: rates of L, R, Ke")
    darc_gamma: tuple[float, ...] = _spec((200.0, 2000.0, 2000.0, 2.5e5),
                                          doc="DARC: diagonal adaptation rates")
    pid_integral_hz: float = _spec(10.0, lo=0.0, hi=1e4, unit="Hz",
                                   doc="PID: integral corner frequency")
    velocity_filter_hz: float = _spec(1000.0, lo=1.0, hi=1e5, unit="Hz",
                                      doc="low-pass on the differenced velocity")
    preview_samples: float = _spec(1.5, lo=0.0, hi=10.0, unit="samples",
                                   doc="feed-forward preview: command delay + ZOH")
    bounds: Bounds = _spec(factory=Bounds)
    initial: Initial = _spec(factory=Initial)
    estimator: Estimator = _spec(factory=Estimator)


# --------------------------------------------------------------------------- trajectory

PATH_KINDS = ("circle", "line", "figure_eight", "csv")

@dataclass(frozen=True)
class XYPath:
    """A path in the plane shared by two axes (an XY stage): each axis follows one coordinate.

    The path starts where the axes stand at rest, (0, 0), and its parameter speeds up and slows
    down along a quintic smoothstep over ``ramp_s`` so the accelerations stay bounded."""
    axes: tuple[str, ...] = _spec(("x", "y"), doc="the two axes, first follows the path's x, second its y")
    kind: str = _spec("circle", choices=PATH_KINDS)
    center_m: tuple[float, ...] = _spec((0.0, 0.05), unit="m", doc="circle: its centre [x, y]")
    radius_m: float = _spec(0.05, lo=0.0, hi=10.0, lo_open=True, unit="m", doc="circle: radius")
    start_angle_deg: float = _spec(-90.0, lo=-360.0, hi=360.0, unit="deg",
                                   doc="circle: the angle of the start point, which must be (0, 0)")
    revolutions: float = _spec(1.0, lo=0.0, hi=1e4, lo_open=True,
                               doc="circle, figure_eight: how many times round")
    end_m: tuple[float, ...] = _spec((0.1, 0.05), unit="m", doc="line: from (0, 0) to this point [x, y]")
    size_m: float = _spec(0.05, lo=0.0, hi=10.0, lo_open=True, unit="m",
                          doc="figure_eight: half its width (x = size sin p, y = size/2 sin 2p)")
    speed_m_s: float = _spec(0.2, lo=0.0, hi=100.0, lo_open=True, unit="m/s",
                             doc="cruising speed along the path (figure_eight: at its crossing)")
    ramp_s: float = _spec(0.2, lo=0.0, hi=1e3, lo_open=True, unit="s",
                          doc="time to reach the cruising speed, and to stop from it")
    file: str = _spec("", doc="csv: columns t_s,x_m,y_m, evenly spaced, starting at (0, 0)", max_len=MAX_PATH)


@dataclass(frozen=True)
class Trajectory:
    kind: str = _spec("point_to_point", choices=("point_to_point", "sine", "multisine", "csv", "path"),
                      doc="path: one coordinate of trajectory.path (an XY path, set per axis by axes/path)")
    distance: float = _spec(0.4, lo=0.0, hi=100.0, lo_open=True, unit="m")
    v_max: float = _spec(1.0, lo=0.0, hi=100.0, lo_open=True, unit="m/s")
    a_max: float = _spec(12.0, lo=0.0, hi=1e4, lo_open=True, unit="m/s^2")
    j_max: float = _spec(1200.0, lo=0.0, hi=1e7, lo_open=True, unit="m/s^3")
    dwell_s: float = _spec(0.4, lo=0.0, hi=1e4, unit="s")
    cycles: int = _spec(5, lo=1, hi=100000, doc="back-and-forth cycles")
    amplitude: float = _spec(0.1, lo=0.0, hi=100.0, lo_open=True, unit="m")
    frequency_hz: float = _spec(1.0, lo=0.0, hi=1e3, lo_open=True, unit="Hz")
    frequencies_hz: tuple[float, ...] = _spec((0.5, 1.3, 2.9), doc="multisine components")
    amplitudes: tuple[float, ...] = _spec((0.1, 0.03, 0.01), unit="m",
                                          doc="multisine amplitudes")
    file: str = _spec("", doc="csv: columns t_s,position_m", max_len=MAX_PATH)
    path: XYPath | None = _spec(None, doc="path: the XY path this axis follows one coordinate of")
    path_coordinate: int = _spec(0, lo=0, hi=1, doc="path: 0 follows the path's x, 1 its y")


# --------------------------------------------------------------------------- bus, drive, telemetry

@dataclass(frozen=True)
class Bus:
    """The CAN bus, passed to python-can's ``can.Bus(interface=..., channel=...)``."""
    interface: str = _spec("virtual", doc="python-can interface: virtual, socketcan, remote, ...")
    channel: str = _spec("motor_twin", doc="virtual channel name, vcan0, can0, ws://host:port/")
    bitrate: int = _spec(1_000_000, lo=10_000, hi=1_000_000, unit="bit/s")
    worst_case_stuffing: bool = _spec(False, doc="timing model: worst-case bit stuffing")
    fd: bool = _spec(False, doc="CAN FD: the PDOs go in FD frames with the bit-rate switch (CiA 402 PDOs "
                                "in FD frames, not CANopen FD); SYNC, heartbeat, SDO, EMCY stay classical")
    data_bitrate: int = _spec(5_000_000, lo=10_000, hi=8_000_000, unit="bit/s",
                              doc="CAN FD data phase (bus.fd); the arbitration phase runs at bus.bitrate")
    shared_rpdo: bool = _spec(False, doc="several axes on this bus: every axis's controlword and target force in "
                                         "one RPDO on the first node's COB-ID (4 bytes each; the drives need "
                                         "dummy mapping); one axis: no effect")
    margin_pct: float = _spec(20.0, lo=0.0, hi=90.0, unit="%",
                              doc="bus time kept free of cyclic frames for SDO and EMCY: the cyclic load at "
                                  "worst-case bit stuffing must stay within 100 % minus this (20 %: at 2 kHz "
                                  "and 1 Mbit/s 100 us a cycle, an SDO request and answer within 3 cycles)")


@dataclass(frozen=True)
class Drive:
    kind: str = _spec("twin", choices=("twin", "cia402"),
                      doc="twin: the simulated drive on the bus; cia402: any drive that answers")
    node_id: int = _spec(1, lo=1, hi=127)
    watchdog_cycles: int = _spec(20, lo=1, hi=10000,
                                 doc="SYNC/RPDO missing this many cycles -> fault (20 = 10 ms at "
                                     "2 kHz: a desktop OS stalls a Python master for a few ms)")
    following_error_limit: float = _spec(0.01, lo=0.0, hi=100.0, lo_open=True, unit="m")
    position_limits: tuple[float, float] = _spec((-1.0, 1.0), unit="m")
    rated_force: float | None = _spec(None, lo=0.0, hi=1e6, lo_open=True, unit="N",
                                      doc="0x6076 (force commands are per mille of it); default: what the "
                                          "drive reports (the twin's is 100 N); set: the drive must agree")
    eds: str = _spec("", doc="EDS of the drive for the master (default: the twin's shipped EDS)",
                     max_len=MAX_PATH)
    response_timeout_s: float = _spec(5.0, lo=0.0, hi=3600.0, lo_open=True, unit="s",
                                      doc="lockstep: how long the master waits for the drive's TPDOs "
                                          "after a SYNC before it gives up")
    sdo_timeout_s: float = _spec(0.3, lo=0.0, hi=60.0, lo_open=True, unit="s",
                                 doc="how long the master waits for the drive's answer to one SDO request "
                                     "(canopen's default 0.3 s; a slow guest or a loaded bus needs more)")
    sdo_retries: int = _spec(2, lo=0, hi=10,
                             doc="how often an SDO request left unanswered is sent again before the "
                                 "set-up fails (every request the master sends is safe to repeat)")
    heartbeat_timeout_ms: int = _spec(50, lo=0, hi=65535, unit="ms",
                                      doc="0x1016: the drive reacts (drive.abort_connection) when the "
                                          "master's heartbeat stays away this long; 0: not watched")
    abort_connection: str = _spec("quick_stop", choices=("none", "fault", "disable_voltage", "quick_stop"),
                                  doc="0x6007: what the drive does when it loses the master")
    heartbeat_ms: int = _spec(100, lo=0, hi=65535, unit="ms",
                              doc="0x1017 the master asks of the drive (0: leave it), and watches")
    pdo: str = _spec("write", choices=("write", "keep"),
                     doc="write: the master maps what it needs; keep: use the drive's own mapping")
    reset_fault: bool = _spec(False, doc="reset a latched drive fault before enabling (--reset-fault)")
    stop_timeout_s: float = _spec(2.0, lo=0.0, hi=60.0, lo_open=True, unit="s",
                                  doc="quick stop: how long the master keeps cycling for the axis to come "
                                      "to rest before it disables all the same")

    @property
    def twin_rated_force(self) -> float:
        """The rated force of the twin drive (0x6076), N."""
        return 100.0 if self.rated_force is None else self.rated_force


@dataclass(frozen=True)
class Master:
    """The controller's own node on the bus (the CiA 402 master)."""
    node_id: int = _spec(127, lo=1, hi=127, doc="its heartbeat goes out on 0x700 + node_id")
    heartbeat_ms: int = _spec(10, lo=1, hi=65535, unit="ms",
                              doc="heartbeat period; the drive's consumer (0x1016) watches it")


@dataclass(frozen=True)
class Telemetry:
    rerun: tuple[str, ...] = _spec(("off",),
                                   doc="off | spawn | connect[=URL] | save=PATH.rrd (several allowed)",
                                   max_len=MAX_PATH)




# --------------------------------------------------------------------------- health

@dataclass(frozen=True)
class Health:
    """The session's health record (motor_twin/health, docs/health.md)."""
    store: str = _spec("", doc="health store the session's record is appended to: an SQLite file or a "
                               "postgresql:// URL ('': none; "
                               "--health STORE sets it)", max_len=MAX_PATH)
    axis: str = _spec("", doc="the axis's name: the record's key for an in-process run (required there); "
                              "over a bus the drive's 0x1018 identity is the key and this is kept beside it")
    temperature_C: float | None = _spec(None, lo=-60.0, hi=300.0, unit="degC",
                                        doc="the axis's temperature during the session, recorded as a "
                                            "condition (the baseline regresses friction on it)")
    temperature_object: str = _spec("", doc="a drive object holding the axis's temperature, INDEX:SUB "
                                            "(e.g. 0x2100:0, manufacturer-specific), read by SDO at the end "
                                            "of a run over the bus when temperature_C is not given",
                                    expect="a drive object in quotes, e.g. '0x2100:0' (unquoted, YAML reads "
                                           "0x2100 or 2100:0 as a number)")
    temperature_scale: float = _spec(1.0, lo=0.0, hi=1e3, lo_open=True, unit="degC per unit",
                                     doc="temperature_object's value times this is degrees C (0.1: the "
                                         "drive counts tenths of a degree)")

    @property
    def temperature_address(self) -> tuple[int, int] | None:
        """(index, subindex) of temperature_object; None when not given."""
        m = _OBJECT_ADDRESS.fullmatch(self.temperature_object)
        return (int(m.group(1), 16), int(m.group(2))) if m else None


# a drive object as a user writes it: hex index, decimal subindex
_OBJECT_ADDRESS = re.compile(r"0x([0-9A-Fa-f]{4}):(\d{1,3})")


# --------------------------------------------------------------------------- several axes

AXIS_SECTIONS = ("motor", "encoder", "drive", "controller", "trajectory")   # what an axis entry may set
SYNC_KINDS = ("cross_coupling", "mean_difference", "none")


@dataclass(frozen=True)
class Axis:
    """One axis of a multi-axis session: the top-level sections with this entry's keys merged
    over them (the loader merges; each section here is complete)."""
    name: str = _spec("", doc="a short identifier, e.g. x, y, y1, y2", max_len=16)
    motor: Motor = _spec(factory=Motor)
    encoder: Encoder = _spec(factory=Encoder)
    drive: Drive = _spec(factory=Drive)
    controller: Controller = _spec(factory=Controller)
    trajectory: Trajectory = _spec(factory=Trajectory)


@dataclass(frozen=True)
class Racking:
    """A force pair twisting the gantry's beam: +F on the first gantry axis, -F on the second."""
    kind: str = _spec("step", choices=("constant", "step", "sine"))
    value: float = _spec(0.0, lo=-1e5, hi=1e5, unit="N", doc="constant or step size")
    at_s: float = _spec(0.0, lo=0.0, hi=1e6, unit="s", doc="step time")
    amplitude: float = _spec(0.0, lo=0.0, hi=1e5, unit="N", doc="sine amplitude")
    frequency_hz: float = _spec(1.0, lo=0.0, hi=1e4, unit="Hz", doc="sine frequency")


@dataclass(frozen=True)
class Gantry:
    """Two parallel axes carrying one beam: they share a trajectory, the beam couples them as a
    spring and damper on the skew, and a synchronising term holds the skew (docs/axes.md)."""
    axes: tuple[str, ...] = _spec(("y1", "y2"), doc="the two axes; the second follows the first's trajectory")
    sync: str = _spec("cross_coupling", choices=SYNC_KINDS,
                      doc="cross_coupling: each axis's controller, plus -/+ a PD force on the skew; "
                          "mean_difference: both controllers track the mean position, a PD loop the skew; "
                          "none: independent axes")
    sync_kp_N_per_m: float = _spec(1e5, lo=0.0, hi=1e9, unit="N/m", doc="stiffness of the skew term")
    sync_kd_N_s_per_m: float = _spec(100.0, lo=0.0, hi=1e7, unit="N*s/m", doc="damping of the skew term")
    beam_stiffness_N_per_m: float = _spec(2e4, lo=0.0, hi=1e10, unit="N/m",
                                          doc="the beam as a spring on the skew y1 - y2")
    beam_damping_N_s_per_m: float = _spec(20.0, lo=0.0, hi=1e8, unit="N*s/m",
                                          doc="the beam's damping on the skew rate")
    racking: Racking = _spec(factory=Racking)


# --------------------------------------------------------------------------- session

@dataclass(frozen=True)
class Session:
    rate_hz: float = _spec(2000.0, lo=0.0, hi=1e6, lo_open=True, unit="Hz")
    duration_s: float | None = _spec(None, lo=0.0, hi=1e7, lo_open=True, unit="s",
                                     doc="default: the trajectory's own length")
    seed: int = _spec(1, lo=0, hi=2**32 - 1)
    motor: Motor = _spec(factory=Motor)
    encoder: Encoder = _spec(factory=Encoder)
    controller: Controller = _spec(factory=Controller)
    trajectory: Trajectory = _spec(factory=Trajectory)
    clock: str = _spec("lockstep", choices=("lockstep", "realtime"),
                       doc="lockstep: virtual time, deterministic; realtime: wall clock")
    bus: Bus = _spec(factory=Bus)
    drive: Drive = _spec(factory=Drive)
    master: Master = _spec(factory=Master)
    telemetry: Telemetry = _spec(factory=Telemetry)
    health: Health = _spec(factory=Health)
    # several axes (motor_twin/config/axes.py): each entry's sections merged over the ones above
    axes: tuple[Axis, ...] = _spec(factory=tuple, doc="the axes of a multi-axis session (default: one axis)")
    path: XYPath | None = _spec(None, doc="an XY path two of the axes follow")
    gantry: Gantry | None = _spec(None, doc="two axes driving one beam, held square")
    axes_stop: str = _spec("all", choices=("all", "own"),
                           doc="a fault on one axis stops all of them, or its own only")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz
