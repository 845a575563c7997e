"""``python -m gateway.telemetry``: entry point of the telemetry tools."""

import sys

from gateway.telemetry.cli import main

if __name__ == "__main__":
    sys.exit(main())
