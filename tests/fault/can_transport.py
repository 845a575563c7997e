"""A CAN transport for the fault suite: a python-can-remote server bridged to the simrig's bus.

Run as a script (it is the process the suite SIGKILLs and restarts)::

    python tests/fault/can_transport.py --upstream ws://127.0.0.1:S/ --port R [--duration WALL_S]

It serves ``ws://127.0.0.1:R/`` (the gateway's CAN channel) on its own virtual bus and forwards
every frame both ways to the simrig's server at ``--upstream``, like a CAN adapter or a cable
between the gateway and the rig. Killing it cuts the gateway off the rig while the simrig (and
the test's tap on its bus) keeps running. Prints ``can_transport: ready`` once serving.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from simrig.canserver import start_can_server  # noqa: E402 - after the repo path is known

#: recv timeout of the forwarding threads, s.
RECV_TIMEOUT_S = 0.05


def forward(src: can.BusABC, dst: can.BusABC, stop: threading.Event) -> None:
    """Copy frames from ``src`` to ``dst`` until ``stop`` or a link failure (then stop everything)."""
    while not stop.is_set():
        try:
            msg = src.recv(RECV_TIMEOUT_S)
            if msg is not None:
                dst.send(msg)
        except Exception as e:  # noqa: BLE001 - any failure of either side ends the transport
            print(f"can_transport: link failed: {type(e).__name__}: {e}", flush=True)
            stop.set()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--upstream", required=True, help="ws:// URL of the simrig's python-can-remote server")
    parser.add_argument("--port", type=int, required=True, help="port to serve on 127.0.0.1")
    parser.add_argument("--duration", type=float, default=600.0, help="wall seconds before exiting (bound)")
    args = parser.parse_args()
    server = start_can_server("127.0.0.1", args.port)
    local = can.Bus(interface="virtual", channel=server.channel)
    upstream = can.Bus(interface="remote", channel=args.upstream)
    stop = threading.Event()
    threads = [threading.Thread(target=forward, args=(a, b, stop), daemon=True)
               for a, b in ((upstream, local), (local, upstream))]
    for t in threads:
        t.start()
    print(f"can_transport: ready on {server.url} -> {args.upstream}", flush=True)
    deadline = time.monotonic() + args.duration
    while not stop.is_set() and time.monotonic() < deadline:
        stop.wait(0.2)
    stop.set()
    for t in threads:
        t.join(1.0)
    server.stop()
    local.shutdown()
    upstream.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
