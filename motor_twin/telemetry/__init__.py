"""Recording, metrics and (later) Rerun sinks. Nothing here runs inside the control law."""
