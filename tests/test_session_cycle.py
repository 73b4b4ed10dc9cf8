"""The one cycle every session runs (runtime/cycle.py): what a one-axis run's recording holds,
each axis of a run with several axes holds too."""

from __future__ import annotations

from pathlib import Path

from bus_helpers import channel
from motor_twin.config import load_session
from motor_twin.runtime.hil import run_axes_over_bus, run_over_bus

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
SHORT = "duration_s=0.05"


def _enabled(recorder) -> list[str]:
    return [text for _, level, text in recorder.events if level == "INFO" and "operation enabled" in text]


def test_each_axis_recording_shows_its_node_coming_up_as_a_one_axis_recording_does():
    """The event log a recording keeps (the Rerun view's) names the moment each drive reached
    operation enabled, also when several nodes share the bus."""
    one = run_over_bus(load_session(None, [SHORT, f"bus.channel={channel()}"]))
    assert one.report["ended"] == "completed"
    assert len(_enabled(one.recorder)) == 1

    xy = run_axes_over_bus(load_session(CONFIGS / "xy.yaml", [SHORT, f"bus.channel={channel()}"]))
    assert xy.report["ended"] == "completed"
    for name, result in zip(xy.names, xy.results):
        events = _enabled(result.recorder)
        assert len(events) == 1, f"axis {name}: {result.recorder.events}"
        assert events[0].startswith(f"node {result.report['node_id']} "), events[0]
