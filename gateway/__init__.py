"""CAN-bus HIL diagnostic gateway implementing Cao et al. (Actuators 2022, 11, 113).

The numeric core (models, virtual model, synthesis, verification, filter, thresholds,
offline simulation) does no I/O; the CLI and runtime modules own files, buses and recordings.
"""

from gateway.errors import ConfigError, FrameError, GatewayError, SynthesisError

__all__ = ["ConfigError", "FrameError", "GatewayError", "SynthesisError"]
__version__ = "0.1.0"
