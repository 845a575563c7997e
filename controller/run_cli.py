"""``python -m controller run``: the live controller process (drilling program over Zenoh).

Options override the TOML config (``--config``), which overrides the preset. The program waits in
phase WAIT_START (nothing moves, no tare) until an operator publishes ``cmd/program`` start
(``python -m controller program start``); ``--start`` starts at once (benches and tests only: the
systemd unit never passes it). The first SIGINT / SIGTERM asks the program to finish (pull off
bottom, stop rotation); a second one aborts.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from types import FrameType
from typing import Any

import zenoh

from controller.loop import ControllerLoop
from controller.program import Phase
from controller.program_gate import ProgramGate
from controller.runconfig import (
    LAB_WOB_RPM_TORQUE_LIMIT_NM,
    PRESETS,
    ControllerConfig,
    SeekerKind,
    build_program,
    load_config,
)
from gateway.contract.cli_options import add_zenoh_arguments, make_config, positive_float, resolve_config_file
from gateway.contract.errors import ConfigError, LinkError
from gateway.contract.keys import RigKeys

logger = logging.getLogger(__name__)

#: Endpoint the controller connects to when neither the options nor the config name one
#: (the bench's gateway router).
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
#: Exit status when the run ended without reaching DONE (halted, or stopped before finishing).
EXIT_NOT_DONE = 3


def add_run_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``run`` subcommand."""
    p = subparsers.add_parser("run", help="run the drilling program against a gateway over Zenoh",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE", help="controller TOML file (see deploy/rig/controller.toml)")
    p.add_argument("--rig-id", default=None, help="rig id (default: config, else sim0)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None, help="thesis preset (default article2_lab)")
    p.add_argument("--seeker", choices=[k.value for k in SeekerKind], default=None,
                   help="wob (Article 2) or wob_rpm (Article 3 structure); default: the preset's")
    p.add_argument("--wob0", type=float, default=None, metavar="KG", help="initial WOB0, kg")
    p.add_argument("--rpm", type=float, default=None, help="RPM (RPM0 for wob_rpm)")
    p.add_argument("--torque-limit", type=float, default=None, metavar="NM",
                   help="torque limit for the constraint handling, N.m (default: none / the preset's)")
    p.add_argument("--warm-start", action="store_true", default=None,
                   help="warm start: a WOB step test inside the limits, ES from the fitted optimum (thesis 5.2)")
    p.add_argument("--objective", choices=("rop_mu_wob", "mse", "rop_over_mse"), default=None,
                   help="objective: rop_mu_wob (wob seeker default), mse (wob_rpm default) or rop_over_mse")
    p.add_argument("--formation-guard", action="store_true", default=None,
                   help="formation-change guard: drop the window and re-excite when the drilling response steps")
    p.add_argument("--founder-layer", action="store_true",
                   help="the seeker sees the ROP through Article 2's software founder layer (Eq. 17)")
    p.add_argument("--target-depth", type=float, default=None, metavar="M",
                   help="stop at this depth below the tag point, m")
    p.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                   help="leave after this many seconds of wall-clock time (the program is asked to finish)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="RIG_S",
                   help="finish the program (pull off, stop rotation) this many seconds of rig time after the "
                        "first measurement (the bench's bound: the same rig time every lock-step run)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="leave once the program is DONE (or halted with every resume used)")
    p.add_argument("--max-resumes", type=int, default=None, metavar="N",
                   help="re-tag attempts after halts before staying halted (default: config, else 5)")
    p.add_argument("--start", action="store_true",
                   help="start the program at once instead of waiting in WAIT_START for an operator's "
                        "cmd/program start (benches and tests; never on a real rig's service)")
    add_zenoh_arguments(p)
    p.set_defaults(func=run_command)
    return p


def config_from_args(args: argparse.Namespace) -> ControllerConfig:
    """The controller config: TOML file (or defaults), then the command-line overrides."""
    cfg = load_config(args.config) if args.config else ControllerConfig()
    cfg = cfg.with_overrides(preset=args.preset, kind=SeekerKind(args.seeker) if args.seeker else None,
                             wob0_kg=args.wob0, rpm=args.rpm, torque_limit_nm=args.torque_limit,
                             warm_start=args.warm_start, formation_guard=args.formation_guard,
                             objective=args.objective)
    if args.rig_id is not None:
        cfg.rig_id = args.rig_id
        cfg.__post_init__()
    if args.target_depth is not None:
        if not args.target_depth > 0:
            raise ConfigError(f"--target-depth must be > 0 m, got {args.target_depth}")
        cfg.program.target_depth_m = args.target_depth
    if args.founder_layer:
        cfg.program.founder_layer = True
    if args.exit_when_done:
        cfg.loop.exit_when_done = True
    if args.max_resumes is not None:
        if args.max_resumes < 0:
            raise ConfigError(f"--max-resumes must be >= 0, got {args.max_resumes}")
        cfg.loop.max_resumes = args.max_resumes
    return cfg


def zenoh_config(args: argparse.Namespace, cfg: ControllerConfig) -> zenoh.Config:
    """Zenoh config: command line first, then ``[zenoh]``, then :data:`DEFAULT_CONNECT` (unless a file is given)."""
    z = cfg.zenoh
    connect = args.connect or z.connect
    listen = args.listen or z.listen
    config_file = resolve_config_file(args.zenoh_config, z.config_file)
    # A Zenoh config file names its own endpoints (the secure deploy configs do): the default
    # endpoint applies only when nothing at all says where the gateway is.
    if not connect and not listen and not config_file:
        connect = [DEFAULT_CONNECT]
    return make_config(mode=args.mode or z.mode, connect=connect, listen=listen,
                       config_file=config_file,
                       multicast_scouting=args.multicast_scouting, lease_ms=args.lease_ms)


def run_command(args: argparse.Namespace) -> int:
    """Run the controller until DONE (with ``--exit-when-done``), ``--wall-duration`` or a signal."""
    cfg = config_from_args(args)
    program = build_program(cfg)
    if args.start:
        logger.warning("--start: starting the program without waiting for an operator")
        program.start()
    gate = ProgramGate(ttl_s=cfg.loop.program_ttl_s, future_tolerance_s=cfg.loop.program_future_tolerance_s)
    with zenoh.open(zenoh_config(args, cfg)) as session:
        loop = ControllerLoop(session, RigKeys(cfg.rig_id), program, state_hz=cfg.loop.state_hz,
                              meas_timeout_s=cfg.loop.meas_timeout_s, tare_timeout_s=cfg.loop.tare_timeout_s,
                              exit_when_done=cfg.loop.exit_when_done, max_resumes=cfg.loop.max_resumes,
                              static_state=static_state(cfg), program_gate=gate, rig_duration_s=args.duration)
        restore = _install_stop_handlers(loop.stop_event)
        try:
            status = loop.run(duration_s=args.wall_duration)
        finally:
            restore()
    logger.warning("controller finished in %s (%s), WOB0 %.2f kg, halts %d", status.phase.name, status.reason,
                   status.wob0_kg, status.halts)
    if status.phase is Phase.WAIT_GATEWAY:
        # Started, but no gateway ever answered: a wrong endpoint or rig id, or no gateway running.
        where = ", ".join(args.connect or cfg.zenoh.connect) or resolve_config_file(args.zenoh_config,
                                                                                  cfg.zenoh.config_file)
        raise LinkError(f"never reached the gateway of rig {cfg.rig_id} via {where or DEFAULT_CONNECT} "
                        f"({status.reason}): is it running, with this rig id?")
    return 0 if status.phase is Phase.DONE else EXIT_NOT_DONE


def static_state(cfg: ControllerConfig) -> dict[str, Any]:
    """Fixed ``state/controller`` fields of this run (the plots draw the torque limit)."""
    s = cfg.seeker
    torque = s.resolved_torque_limit_nm
    if torque is None and s.resolved_kind is SeekerKind.WOB_RPM:
        torque = LAB_WOB_RPM_TORQUE_LIMIT_NM
    return {"seeker": s.resolved_kind.value, "preset": s.preset, "torque_limit_nm": torque,
            "warm_start": s.warm_start, "objective": s.objective,
            "target_depth_m": cfg.program.target_depth_m}


def _install_stop_handlers(stop: threading.Event) -> Any:
    """First SIGINT/SIGTERM: graceful stop; second: KeyboardInterrupt. Returns a restore function."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        logger.warning("signal %d: finishing (pull off, stop rotation)", signum)
        stop.set()

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, h in old.items():
            signal.signal(sig, h)

    return restore
