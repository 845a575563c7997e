"""``python -m gateway``: the gateway command line (see :mod:`gateway.cli`)."""

import sys

from gateway.cli import main

sys.exit(main())
