"""One exception hierarchy for the whole product.

Every error is also a built-in type, so callers that only know Python's own exceptions still
catch it (python-can and python-control do the same).
"""

from __future__ import annotations


class GatewayError(Exception):
    """Base of every error raised by this package."""


class ConfigError(GatewayError, ValueError):
    """A configuration, model, scenario or artifact file is invalid.

    Messages name the field, what was expected and what was seen, e.g.
    ``agents.2.neighbours: expected a list of agent ids, got 'all'``.
    """


class SynthesisError(GatewayError, RuntimeError):
    """A filter design is infeasible, or its independent verification failed."""


class OutputError(GatewayError, OSError):
    """A file or directory a command writes cannot be written: permission refused, a full
    disk, a directory where a file is expected. The message names the path."""


class FrameError(GatewayError, ValueError):
    """A CAN frame is malformed (length, CRC, counter, range)."""
