"""The layout of a motor_twin Rerun recording: entity paths, timelines, metadata keys.

One table shared by the writer (rerun_sink), the reader (recording) and the blueprint, so
that what is logged, what is read back and what is shown cannot disagree. Every run lives
under its own entity tree ``/<label>/...`` (label = controller kind by default), so the runs
of ``motor-twin compare`` share one recording and overlay in the same plots.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

APPLICATION_ID = "motor_twin"
FORMAT = "motor_twin.recording"
FORMAT_VERSION = 1

TIMELINE = "session_time"    # duration timeline: t = k * Ts of the session
CYCLE = "cycle"              # sequence timeline: the cycle counter k

SESSION_DOC = "session"              # static JSON: controller, rate, config, bounds, ...
SUMMARY_DOC = "session/summary"      # static JSON written at the end: wall time, drive stats
EVENTS = "loop/events"               # TextLog: drive state, faults, EMCY, telemetry notes
EXTRA_PREFIX = "loop/"               # extra scalar channels (recorder.add_channel)


@dataclass(frozen=True)
class Dense:
    """A per-cycle entity: one or more recorder signals as one multi-series Scalars row.

    Signals that share an entity share its two time columns, which keeps files small.
    ``scale`` converts the recorder's SI value to the logged unit (z1 in um)."""
    path: str
    signals: tuple[str, ...]
    names: tuple[str, ...]
    scale: float = 1.0


DENSE = (
    Dense("tracking/position_m", ("position_m", "desired_m"), ("position", "desired")),
    Dense("tracking/z1_um", ("z1_m",), ("z1 tracking error",), 1e6),
    Dense("tracking/z2_m_s", ("z2_m_s",), ("z2",)),
    Dense("force_N", ("force_cmd_N", "force_applied_N"), ("command", "applied")),
    Dense("internals/dc_hat_N", ("dc_hat_N",), ("dc_hat",)),
    Dense("internals/eps_N", ("eps_N",), ("prediction error",)),
    Dense("internals/gamma_trace", ("gamma_trace",), ("trace(Gamma)",)),
    Dense("internals/excitation", ("excitation",), ("excitation ||phi_f||^2",)),
    Dense("internals/adapting", ("adapting",), ("adapting (0/1)",)),
    Dense("loop/compute_us", ("compute_us",), ("control step",)),
)

# Persistent excitation, eq. (47), per window (one trajectory cycle, one move), logged at the
# end of each window when the run has finished: excitation/<kind>_lambda_min and _cond.
EXCITATION = "excitation"


def excitation_path(kind: str, what: str) -> str:
    return f"{EXCITATION}/{kind}_{what}"


# Covariance extremes are derived by the streamer from the recorded Gamma samples (optional).
COV_EIG = Dense("internals/gamma_eig", ("gamma_eig_min", "gamma_eig_max"),
                ("lambda_min(Gamma)", "lambda_max(Gamma)"))


def estimate_path(name: str) -> str:
    return f"estimates/{name}/estimate"


def truth_path(name: str) -> str:
    return f"estimates/{name}/true"


def bounds_path(name: str) -> str:
    return f"estimates/{name}/bounds"


def entity_label(text: str) -> str:
    """A run label usable as one entity-path part (letters, digits, _ and -)."""
    label = re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_")
    return label or "run"
