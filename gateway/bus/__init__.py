"""The CAN bus edge: the DBC codec of the HIL bus (frames, CRC, bus load)."""
