"""The twin drive node: CiA 402 slave firmware around ``motor_twin.plant``, with its EDS file."""
