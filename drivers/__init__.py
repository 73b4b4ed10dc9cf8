"""The seam between the controller and hardware: one Drive interface, several drives."""
