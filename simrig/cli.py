"""Command line of the simulated rig: ``python -m simrig run|demo`` (also ``rig-simrig``).

``run`` puts the lab rig on a CAN bus: any python-can bus (``-i/-c`` and friends, python-can's
own options) or, with ``--serve-can HOST:PORT``, a python-can-remote server on its own virtual
bus in this process, so other processes can join with ``-i remote -c ws://HOST:PORT/``.
``demo`` runs a short in-process drill-off and prints WOB vs ROP with and without the founder
layer. ``bench`` (``make bench``) is the three-process bench of :mod:`simrig.bench`.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import can
from can.cli import create_bus_from_namespace

from gateway.contract.cli_main import CliParser, prepare_parser, run_main
from gateway.contract.cli_options import add_can_arguments, bus_description, bus_open_error_text, positive_float
from gateway.contract.errors import ConfigError
from gateway.contract.extras import import_extra
from simrig.bench import add_bench_parser
from simrig.demo import drill_off, format_table
from simrig.faults import FaultSchedule, add_fault_argument
from simrig.formations import FORMATIONS, by_name
from simrig.founder import founder_rop
from simrig.lockstep import DEFAULT_ACK_TIMEOUT_S, LockstepRunner, parse_speed
from simrig.node import SimRigNode
from simrig.plant import LabRig, LabRigConfig
from simrig.sweep import add_sweep_parser

if TYPE_CHECKING:
    from simrig.cia402_rig import Cia402Drives

logger = logging.getLogger(__name__)
#: ``--drives`` choices (the gateway's ``[drives] profile`` names).
DRIVE_PROFILES = ("rigbus", "cia402")

#: Default bind address of ``--serve-can`` (simrig.canserver.DEFAULT_HOST; that module needs [desk]).
DEFAULT_CAN_HOST = "127.0.0.1"


def _add_rig_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--formation", choices=sorted(FORMATIONS), default="A", type=str.upper,
                        help="rock sample: A (concrete A, UCS 25 MPa), B (concrete B, UCS 35 MPa) or "
                             "AB (20 cm of A over 40 cm of B, Article 2 Experiment 4); default A")
    parser.add_argument("--founder", action=argparse.BooleanOptionalAction, default=None,
                        help="simulated-founder layer of Article 2 Eq. 17 on the bit's ROP above 7 cm/min "
                             "(default: on, as in the experiments)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser(
        "run", help="run the simulated rig as a CAN node",
        description="Run the simulated Drillbotics lab rig as a CAN node speaking gateway/contract/rig.dbc: "
                    "50 Hz rig steps, measurement frames at their DBC cycle times, RIG_CLOCK every step.")
    add_can_arguments(parser)
    add_drives_argument(parser)
    parser.add_argument("--serve-can", metavar="HOST:PORT", default=None,
                        help="host a python-can-remote server on its own virtual bus (for machines without "
                             f"kernel CAN; needs rigbus[desk]); HOST defaults to {DEFAULT_CAN_HOST}, PORT 0 picks "
                             "a free port. "
                             "Prints the ws:// URL clients use with -i remote -c URL")
    parser.add_argument("--speed", type=parse_speed, default=1.0,
                        help="rig time per wall time (default 1; larger runs faster, flat out if the "
                             "machine cannot keep up); carried in RIG_CLOCK. With --lockstep, max: as fast "
                             "as the gateway and controller answer")
    parser.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=False,
                        help="lock-step rig time: each step waits for the gateway's STEP_ACK (RIG_CLOCK "
                             "lockstep flag; docs/simrig.md). Default off: free-running as a real rig")
    parser.add_argument("--ack-timeout", type=positive_float, default=DEFAULT_ACK_TIMEOUT_S, metavar="SECONDS",
                        help="lock-step: wall time without a STEP_ACK after which rig time runs on "
                             f"(default {DEFAULT_ACK_TIMEOUT_S:g} s)")
    _add_rig_arguments(parser)
    add_fault_argument(parser)
    parser.add_argument("--duration", type=positive_float, default=None, metavar="RIG_S",
                        help="stop after this many seconds of rig time (default: run until Ctrl-C / SIGTERM). "
                             "SIGUSR1 presses the rig's e-stop, SIGUSR2 releases it")
    parser.set_defaults(func=run_command)


def add_demo_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser(
        "demo", help="short in-process drill-off (no bus): WOB vs ROP, founder effect",
        description="Drill-off test on the simulated rig in this process: hold WOB steps with a PI "
                    "autodriller, measure ROP from the encoder, in concrete A with and without the "
                    "founder layer and in concrete B, until the top drive stalls.")
    parser.add_argument("--rpm", type=positive_float, default=200.0, help="top-drive speed (default 200 rpm)")
    parser.add_argument("--hold", type=positive_float, default=20.0, metavar="RIG_S",
                        help="rig time per WOB level (default 20 s; ROP from its second half)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    parser.set_defaults(func=demo_command)


def build_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="simrig", description="The simulated Drillbotics lab rig on a CAN bus.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_run_parser(subparsers)
    add_demo_parser(subparsers)
    add_bench_parser(subparsers)
    add_sweep_parser(subparsers)
    return prepare_parser(parser)


def make_rig(formation: str, founder: bool | None, seed: int) -> LabRig:
    """The lab rig for the CLI options (``founder=None`` keeps the preset's founder layers)."""
    stack = by_name(formation)
    if founder is not None:
        stack = stack.with_founder(founder)
    return LabRig(LabRigConfig(formation=stack), rng=seed)


def close_bus(bus: can.BusABC) -> None:
    """Shut ``bus`` down; a link that is already dead (python-can-remote) is only logged."""
    try:
        bus.shutdown()
    except (can.CanError, OSError) as e:
        logger.warning("closing %s failed (link already lost?): %s: %s", bus.channel_info, type(e).__name__, e)
        can.BusABC.shutdown(bus)  # mark it shut down so its __del__ does not try again


def add_drives_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drives", choices=DRIVE_PROFILES, default="rigbus",
                        help="how the hoist and top drive speak: rigbus (rig.dbc HOIST_/TOPDRIVE_ frames, default) "
                             "or cia402 (CANopen CiA 402 slaves, nodes 2 and 3, EDS in simrig/eds; needs "
                             "rigbus[cia402])")


def make_drives(profile: str, bus: can.BusABC, rig: LabRig,
                sdo_bus: Callable[[], can.BusABC]) -> Cia402Drives | None:
    """The emulated CiA 402 drives for ``--drives cia402`` (None for rigbus); SDO on a second bus."""
    if profile != "cia402":
        return None
    try:
        from simrig.cia402_rig import Cia402Drives
    except ImportError as e:
        raise ConfigError(f"--drives cia402 needs {e.name}: pip install 'rigbus[cia402]'") from e
    return Cia402Drives(bus, rig, sdo_bus=sdo_bus())


def run_command(ns: argparse.Namespace) -> int:
    """``simrig run``: build the rig and bus, pace the node until the duration or a signal."""
    bus_options = {"interface", "channel"} & set(vars(ns))
    if ns.serve_can is not None and bus_options:
        raise ConfigError("--serve-can hosts its own virtual bus; do not combine it with --interface/--channel")
    faults = FaultSchedule.parse(ns.fault)  # a bad spec is a one-line error before anything starts
    rig = make_rig(ns.formation, ns.founder, ns.seed)
    server = None
    if ns.serve_can is not None:
        canserver = import_extra("simrig.canserver", "desk")
        host, port = canserver.parse_host_port(ns.serve_can)
        if host not in ("127.0.0.1", "localhost", "::1"):
            logger.warning("serving CAN on %s: reachable from other machines", host)
        server = canserver.start_can_server(host, port)
        bus: can.BusABC = can.Bus(interface="virtual", channel=server.channel)
        print(f"simrig: python-can-remote server at {server.url} (virtual channel {server.channel})", flush=True)
    else:
        try:
            bus = create_bus_from_namespace(ns)
        except argparse.ArgumentError as e:
            raise ConfigError(f"{bus_open_error_text(e, bus_description(ns))}; give --interface/--channel "
                              "(or a python-can config file) or --serve-can HOST:PORT") from e
    if not ns.lockstep and not math.isfinite(ns.speed):
        raise ConfigError("--speed max needs --lockstep (a free-running rig needs a finite pace)")
    stop = threading.Event()
    drives = make_drives(ns.drives, bus, rig, lambda: can.Bus(interface="virtual", channel=server.channel)
                         if server is not None else create_bus_from_namespace(ns))
    node = SimRigNode(bus, rig, speed=ns.speed, faults=faults, drives=drives)
    runner = LockstepRunner(node, ack_timeout_s=ns.ack_timeout) if ns.lockstep else None
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        # the rig's e-stop button: SIGUSR1 presses it, SIGUSR2 releases it (drives then need a reset)
        signal.signal(signal.SIGUSR1, lambda *_: node.press_estop())
        signal.signal(signal.SIGUSR2, lambda *_: node.release_estop())
    logger.info("simrig on %s: formation %s, speed %g, seed %d%s", bus.channel_info, ns.formation, ns.speed, ns.seed,
                ", lock-step" if runner else "")
    try:
        if runner is not None:
            runner.run(duration_s=ns.duration, stop=stop)
        else:
            node.run(duration_s=ns.duration, stop=stop)
    except KeyboardInterrupt:
        pass
    finally:
        if drives is not None:
            drives.close()
        close_bus(bus)
        if server is not None:
            server.stop()
    c = node.counters
    print(f"simrig: stopped at rig time {rig.t_s:.2f} s: {c.tx_frames} frames sent, {c.rx_commands} commands, "
          f"{c.bad_total} bad frames {dict(c.bad_frames)}, timeouts {dict(c.command_timeouts)}, "
          f"{c.link_errors} link errors, {c.late_master_waits} waits for a late master", flush=True)
    if runner is not None:
        lc = runner.counters
        print(f"simrig: lock-step: {lc.acks} acks, {lc.ack_timeouts} steps without one, {lc.stale_acks} stale, "
              f"{lc.hellos} start-up clock frames, {lc.wait_wall_s:.2f} s wall waiting", flush=True)
    return 0


def demo_command(ns: argparse.Namespace) -> int:
    """``simrig demo``: drill-off tables for A without/with founder and B."""
    columns = {
        "A, no founder": drill_off(by_name("A").with_founder(False), rpm=ns.rpm, hold_s=ns.hold, seed=ns.seed),
        "A, founder (Eq. 17)": drill_off(by_name("A"), rpm=ns.rpm, hold_s=ns.hold, seed=ns.seed),
        "B": drill_off(by_name("B"), rpm=ns.rpm, hold_s=ns.hold, seed=ns.seed),
    }
    print(f"Drill-off on the simulated lab rig at {ns.rpm:g} rpm ({ns.hold:g} s per WOB level, ROP from the encoder)")
    print(format_table(columns))
    print(f"Founder layer (Eq. 17): raw 7 -> {founder_rop(7.0):.2f}, 10 -> {founder_rop(10.0):.2f}, "
          f"13 -> {founder_rop(13.0):.2f} cm/min. The top drive stalls above 7.2 N.m (about 50 kg).")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv)
