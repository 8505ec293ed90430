"""The CAN bus edge: the DBC codec of the HIL bus (``codec``), its frame values (``frames``),
E2E CRC (``e2e``), bus load (``load``), protocol facts (``protocol``), health counters, and
the in-process zero-copy bus of the embedded rig (``embedded``)."""
