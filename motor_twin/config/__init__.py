"""Session configuration: YAML -> frozen, validated dataclasses in SI units.

- ``schema``: every key a user can write, as a dataclass field with its range and unit.
- ``convert``: plain YAML data -> the dataclasses, each value checked against its field.
- ``checks``: the rules that tie several keys together; ``drive_ranges``: the values the
  drive's objects must hold; ``rerun_modes``: the ``telemetry.rerun`` entries.
- ``axes``: several axes in one session, and each as a one-axis session (``axis_sessions``).
- ``loader``: a session from a file (or the defaults) and ``key=value`` overrides.
- ``plain``: a session as plain data and back (recordings, ``twin-config``, ``check``'s rows).
- ``safe_text``: user text read safely (UTF-8, YAML without surprises, values quoted short);
  ``yaml_file``: a user's YAML file read, its failures one line naming the file.

Errors are :class:`ConfigError`, naming the dotted key and what is allowed. The names below
are the package's interface: import them from ``motor_twin.config``.
"""

from motor_twin.config.axes import axis_names, axis_seed, axis_sessions
from motor_twin.config.checks import check_consistency, check_controller_for_model, gamma_matrix
from motor_twin.config.convert import build
from motor_twin.config.errors import ConfigError
from motor_twin.config.loader import load_session, session_data, session_from_data, set_value
from motor_twin.config.plain import describe, session_from_record, session_to_data
from motor_twin.config.rerun_modes import DEFAULT_RERUN_URL, RerunMode, parse_rerun_modes
from motor_twin.config.schema import (COMPENSATION_FORMS, CONTROLLER_KINDS, DISTURBANCE_KEYS, ELECTRICAL_NAMES, MAX_PATH, MAX_STRING,
                                      PARAMETER_NAMES, Bounds, Bus, Controller, Disturbance, Drive, Encoder,
                                      Estimator, Harmonic, Health, Initial, Master, Motor, PayloadChange, Ripple,
                                      Session, Telemetry, Trajectory, controllers_for)

__all__ = ["axis_names", "axis_seed", "axis_sessions", "COMPENSATION_FORMS", "CONTROLLER_KINDS", "DEFAULT_RERUN_URL", "DISTURBANCE_KEYS", "ELECTRICAL_NAMES", "MAX_PATH", "MAX_STRING",
           "PARAMETER_NAMES", "Bounds", "Bus", "ConfigError", "Controller", "Disturbance", "Drive", "Encoder",
           "Estimator", "Harmonic", "Health", "Initial", "Master", "Motor", "PayloadChange", "RerunMode", "Ripple",
           "Session", "Telemetry", "Trajectory", "build", "check_consistency", "check_controller_for_model",
           "controllers_for", "describe", "gamma_matrix", "load_session", "parse_rerun_modes", "session_data",
           "session_from_data", "session_from_record", "session_to_data", "set_value"]
