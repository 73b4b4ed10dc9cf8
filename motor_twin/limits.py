"""Symmetric saturation, the one clamp of the project.

A leaf shared by the controller (its command limit), the plant (the drive's force or
voltage limit) and the master (per mille commands), so none imports another for it.
"""

from __future__ import annotations


def clamp(value: float, limit: float) -> float:
    """``value`` limited to [-limit, limit] (``limit`` >= 0)."""
    return limit if value > limit else -limit if value < -limit else value
