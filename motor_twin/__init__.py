"""motor_twin: a CAN-bus digital twin of an epoxy-core linear motor drive, and Yao's DIARC."""

__version__ = "0.1.0"
