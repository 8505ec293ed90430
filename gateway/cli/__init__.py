"""The ``hil-fdi`` command line."""

from gateway.cli.main_ import main

__all__ = ["main"]
