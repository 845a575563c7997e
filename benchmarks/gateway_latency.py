"""Gateway latency benchmark: ``python benchmarks/gateway_latency.py [--json] [--samples N]``.

Runs :mod:`rigbus_bench.gateway_bench` (the same as ``python -m gateway bench``): command->CAN and
CAN->meas latency p50/p99 against raw Zenoh and python-can-remote baselines measured in the
same run, and the highest lossless frame rate.
"""

from __future__ import annotations

import sys

from gateway.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
