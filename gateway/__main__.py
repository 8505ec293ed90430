"""``python -m gateway`` is the ``hil-fdi`` command."""

import sys

from gateway.cli import main

sys.exit(main())
