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
CYCLE = "cycle"              # sequence timeline: the i-th cycle run (the recorder row; < k after missed cycles)

SESSION_DOC = "session"              # static JSON: controller, rate, config, bounds, ...
SUMMARY_DOC = "session/summary"      # static JSON written at the end: wall time, drive stats
EVENTS = "loop/events"               # TextLog: drive state, faults, EMCY, telemetry notes
EXTRA_PREFIX = "loop/"               # extra scalar channels (recorder.add_channel)
SESSION_TEXT = "session/overview"    # static Markdown: the session for a person to read
RESULTS_DOC = "results"              # static Markdown at the root: the metrics table of every run

# Derived for display by the streamer thread (never by the loop); the reader ignores them.
Z1_BAND = "tracking/z1_band_um"      # +-1 encoder count, um
Z1_MARKS = "tracking/z1_marks_um"    # +-e_F over the last motion cycle, logged at the end
Z1_PEAK = "tracking/z1_peak_um"      # e_M: a point where |z1| peaks, logged at the end
EVENT_MARKS = "tracking/events_um"   # faults, EMCY, quick stops: points on the z1 plot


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
    Dense("tracking/position_m", ("position_m", "desired_m"), ("position [m]", "desired [m]")),
    Dense("tracking/z1_um", ("z1_m",), ("z1 [um]",), 1e6),
    Dense("tracking/z2_m_s", ("z2_m_s",), ("z2 [m/s]",)),
    Dense("force_N", ("force_cmd_N", "force_applied_N"), ("command [N]", "applied [N]")),
    Dense("internals/dc_hat_N", ("dc_hat_N",), ("dc_hat [N]",)),
    Dense("internals/eps_N", ("eps_N",), ("eps [N]",)),
    Dense("internals/gamma_trace", ("gamma_trace",), ("trace(Gamma)",)),
    Dense("internals/excitation", ("excitation",), ("||phi_f||^2",)),
    Dense("internals/weak_directions", ("weak_directions",), ("weak directions of the recent window (47)",)),
    Dense("internals/adapting", ("adapting",), ("adapting (0/1)",)),
    Dense("loop/compute_us", ("compute_us",), ("control step [us]",)),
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


_UNIT_SUFFIXES = (("_pct", "%"), ("_us", "us"), ("_cycles", "count"), ("_N", "N"), ("_m", "m"))


def channel_title(name: str) -> str:
    """An extra channel's name as a title with its unit: bus_load_pct -> 'bus load [%]'."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            base = name[: -len(suffix)] if suffix != "_cycles" else name
            return f"{base.replace('_', ' ')} [{unit}]"
    return name.replace("_", " ")


def parameter_unit(name: str) -> str:
    """The unit of an estimated parameter ('' for one the config does not know)."""
    import dataclasses

    from motor_twin.config import Bounds

    fields = {f.name: f for f in dataclasses.fields(Bounds)}
    return fields[name].metadata.get("unit", "") if name in fields else ""


def error_path(name: str) -> str:
    return f"estimates/{name}/error_pct"


# One colour per run (the same in every plot), and colours no run uses for the references.
RUN_COLORS = {"diarc": (31, 119, 230), "iarc": (44, 170, 70), "darc": (190, 90, 220), "pid": (255, 140, 20)}
SPARE_COLORS = ((0, 190, 200), (230, 90, 140), (160, 130, 60), (120, 160, 255))
COLOR_NAMES = {(31, 119, 230): "blue", (44, 170, 70): "green", (190, 90, 220): "purple", (255, 140, 20): "orange",
               (0, 190, 200): "cyan", (230, 90, 140): "pink", (160, 130, 60): "brown", (120, 160, 255): "light blue"}
REFERENCE = (235, 235, 235)    # desired position, true parameter: near white on the dark viewer
SECOND = REFERENCE             # the second signal of a pair (applied force): white, thin
BOUNDS = (130, 130, 130)       # parameter bounds, the +-1 count band: grey
MARK = (255, 60, 60)           # faults, EMCY, quick stops; the e_F marks


def run_color(label: str, controller: str | None = None, order: int = 0) -> tuple[int, int, int]:
    """The colour of one run: its controller's, else a spare one by run order."""
    for key in (label, controller):
        if key in RUN_COLORS:
            return RUN_COLORS[key]
    return SPARE_COLORS[order % len(SPARE_COLORS)]


def line_width(order: int) -> float:
    """Runs drawn earlier get wider lines, so a later run lying on the same values (DIARC's
    and IARC's estimates share one estimator) leaves the earlier one visible beneath it."""
    return max(1.5, 4.5 - 1.0 * order)


def entity_label(text: str) -> str:
    """A run label usable as one entity-path part (letters, digits, _ and -)."""
    label = re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_")
    return label or "run"


def entity_path(text: str) -> str:
    """A run label as an entity path: each '/'-separated part an ``entity_label``, so the
    axes of a multi-axis run nest under ``axes/<name>``; a controller kind is one part."""
    return "/".join(entity_label(part) for part in text.split("/"))


# A session with several axes: each axis's run under AXES/<name>/..., exactly as a one-axis
# run logs under /<label>/...; what the axes do together beside them.
AXES = "axes"
AXES_INFO = "axes/info"                      # static JSON: the axes, the path, the gantry, the figures
XY_DESIRED = "axes/xy/desired_mm"            # LineStrips2D: the desired path, mm
XY_ACTUAL = "axes/xy/actual_mm"              # Points2D per cycle: the measured point, mm
XY_CONTOUR = "axes/xy/contour_error_um"      # Scalars per cycle: distance to the path, um
GANTRY_SKEW = "axes/gantry/skew_um"          # Scalars per cycle: y1 - y2 measured, um
# the recorder channels the multi-axis loop fills per cycle for the entities above (on the
# path's first axis and the gantry's first axis), streamed as the axes' own signals are
XY_X_CHANNEL = "xy_x_m"
XY_Y_CHANNEL = "xy_y_m"
XY_CONTOUR_CHANNEL = "xy_contour_error_m"
GANTRY_SKEW_CHANNEL = "gantry_skew_m"


def axis_label(name: str) -> str:
    """The run label of one axis of a multi-axis run (its entity tree)."""
    return f"{AXES}/{entity_label(name)}"
