"""CiA 402 (CANopen drive profile): the master side, and the profile shared with the twin node."""
