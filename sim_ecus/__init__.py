"""Simulated nodes of the rig: actuator plants (exact discrete models) and, later, the FCC and
ECU processes that put them on a CAN bus."""
