"""The Drive interface: what the control loop needs from any servo drive.

Lifecycle as in ros2_control's hardware components: unconfigured -> configure() ->
inactive -> enable() -> active -> disable(). In the active state the loop calls, once per
cycle k, ``read(t)`` (the drive samples at SYNC k and reports) then ``write(force_N)``
(the command the drive applies from SYNC k+1 on: one-cycle delay, zero-order hold).
"""

from __future__ import annotations

from abc import ABC, abstractmethod


class DriveFault(RuntimeError):
    """The drive is in its fault state (or could not be brought to operation enabled)."""


class Drive(ABC):
    name = "drive"

    def configure(self) -> None:
        """Set up communication and parameters (mode, mapping, cycle)."""

    def enable(self) -> None:
        """Bring the drive to operation enabled."""

    @abstractmethod
    def read(self, t_s: float) -> tuple[float, float]:
        """Cycle k: (position in m at t_k, force in N applied over [t_{k-1}, t_k))."""

    @abstractmethod
    def write(self, force_N: float, demand_m: float | None = None) -> None:
        """Cycle k: target force, applied from t_{k+1} on.

        ``demand_m`` is the desired position at t_k, for drives that monitor the following
        error (CiA 402 0x607A / 0x6065); a drive may ignore it.
        """

    def disable(self) -> None:
        """Leave the drive safe (no force), whatever happened."""

    @property
    def fault(self) -> str | None:
        """None when healthy, else a one-line description of the fault."""
        return None

    def stats(self) -> dict:
        """Drive-side figures for the report (bus load, frame counts, ...)."""
        return {}
