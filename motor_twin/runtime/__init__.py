"""Clocks, bus opening, and the session that wires controller, drive and telemetry together."""
