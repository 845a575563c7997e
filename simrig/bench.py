"""The one-command bench: simrig, gateway and controller as three processes, recorded and summarised.

``python -m simrig bench`` (``make bench``) starts, each as ``sys.executable -m ...``:

1. ``simrig run`` - the lab rig on CAN: ``socketcan vcan0`` if it exists, else a
   python-can-remote server on 127.0.0.1 hosted by the simrig;
2. ``gateway run`` - listening for Zenoh on ``--endpoint`` (default ``tcp/127.0.0.1:7447``);
3. ``gateway.telemetry record`` - the recording of ``rig/<id>/**``;
4. ``controller run --exit-when-done`` - the drilling program (Article 2 style experiment), which
   waits in WAIT_START until ``controller program start`` - run by the bench as an operator would
   run it - publishes ``cmd/program`` start.

By default the rig runs **lock-step** (``--lockstep``, ``simrig run --lockstep``): rig time
advances only when gateway and controller have answered each step, as fast as they answer
(``--speed max``) or paced at ``--speed N``, and the gateway runs with the rig's real timeouts;
the same options and ``--seed`` then give the same ``run.csv``. ``--no-lockstep`` free-runs at
``--speed`` (default 10) with the gateway's rig-time timeouts stretched by speed/2.

It prints one live progress line, ends when the controller is DONE, at the rig-time bound
(``--duration``: then the controller is asked to finish: pull off, stop rotation) or on Ctrl-C,
and then stops the processes (SIGTERM, then SIGKILL after ``TERM_TIMEOUT_S``). The run folder
``runs/<UTC timestamp>/`` gets the recording, a CSV export, the PNG plot (thesis Fig. 6-9 style),
``summary.json``/``summary.txt`` and each process's log.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import socket
import threading
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from gateway.contract.cli_options import add_zenoh_arguments, child_zenoh_args, positive_float
from gateway.contract.errors import ConfigError
from gateway.contract.keys import RigKeys, validate_rig_id
from simrig.bench_procs import ProcessSet
from simrig.bench_summary import format_summary, summarize, trim_at_done, write_summary
from simrig.faults import FaultSchedule, add_fault_argument
from simrig.labconfig import LabRigConfig
from simrig.lockstep import parse_speed

logger = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: ``--founder`` modes (see BenchOptions.founder_mode).
FOUNDER_MODES = ("physical", "measured")
#: Speed of a free-running bench when none is given.
FREE_RUN_SPEED = 10.0
#: Zenoh link lease of a lock-step bench's processes, ms (unless the options name one).
LOCKSTEP_LEASE_MS = 10000
#: A lock-step bench's wall-time bounds assume at least this speed (it runs 20-40x here).
LOCKSTEP_BOUND_SPEED = 1.0
#: SocketCAN interface used when present.
VCAN = "vcan0"


@dataclass
class BenchOptions:
    """What to drill and how (rig time in s)."""

    formation: str = "A"
    founder: bool = True
    #: Where the founder layer (Eq. 17) acts when ``founder``: "physical" (the simulated bit drills
    #: slower) or "measured" (the thesis: the rig drills at the raw ROP, the controller's software
    #: layer gives the seeker the reduced one).
    founder_mode: str = "physical"
    torque_limit_nm: float | None = None
    seeker: str = "wob"
    wob0_kg: float = 15.0
    rpm: float = 200.0
    #: Rig time per wall time; None: ``max`` in lock-step, 10 free-running.
    speed: float | None = None
    lockstep: bool = True
    #: Rig-time bound of the run, s (Article 2 runs: 460-800 s; 1200 s is 2 min wall at 10x).
    duration_s: float = 1200.0
    target_depth_m: float = 0.5
    out_dir: Path = Path("runs")
    endpoint: str = DEFAULT_ENDPOINT
    rig_id: str = "sim0"
    seed: int = 0
    can: str = "auto"  # auto | vcan | remote
    #: Controller warm start (a WOB step test, then ES from the fitted optimum).
    warm_start: bool = False
    #: Controller formation-change guard.
    formation_guard: bool = False
    #: Controller objective (None: the seeker's own).
    objective: str | None = None
    extra_controller_args: list[str] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)  # simrig --fault specs, passed through
    drives: str = "rigbus"  # drive profile of simrig and gateway (--drives rigbus|cia402)
    #: Shared Zenoh options passed on to every child (``-m``, ``--zenoh-config``, extra ``-e``...).
    zenoh_args: list[str] = field(default_factory=list)
    #: Live dashboard (``telemetry web --http``) address; None: no dashboard.
    web: str | None = "127.0.0.1:8080"

    @property
    def pace(self) -> float:
        """The speed in effect (math.inf: lock-step as fast as the participants answer)."""
        if self.speed is not None:
            return self.speed
        return math.inf if self.lockstep else FREE_RUN_SPEED

    @property
    def wall_speed(self) -> float:
        """Speed assumed for the wall-time bounds (lock-step flat out: at least real time)."""
        return min(self.pace, LOCKSTEP_BOUND_SPEED) if self.lockstep else self.pace


def vcan_available(name: str = VCAN) -> bool:
    """True if SocketCAN interface ``name`` exists and AF_CAN sockets work here."""
    if not os.path.exists(f"/sys/class/net/{name}") or not hasattr(socket, "AF_CAN"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((name,))
    except OSError:
        return False
    return True


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint_port(endpoint: str) -> int:
    """Port of a ``tcp/127.0.0.1:PORT`` endpoint (the bench is loopback only)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto != "tcp" or host not in ("127.0.0.1", "localhost") or not port.isdigit():
        raise ValueError(f"bench endpoint must be tcp/127.0.0.1:<port>, got {endpoint!r}")
    return int(port)


def make_run_dir(out_dir: Path) -> Path:
    """``out_dir/<UTC timestamp>`` (suffixed if it exists)."""
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    for n in range(100):
        path = out_dir / (stamp if n == 0 else f"{stamp}-{n}")
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"cannot create a run folder under {out_dir}")


#: Re-tag attempts the bench's controller gets: on a loaded machine the gateway may safe-stop
#: now and then; each resume costs a tag, the ramps and one excitation period of rig time.
BENCH_MAX_RESUMES = 15
#: Simulation speed per doubling of the gateway's rig-time timeouts (see gateway_config_text).
TIMEOUT_SPEED_SCALE = 2.0


def gateway_config_text(rig: LabRigConfig, speed: float, lockstep: bool = False, drives: str = "rigbus") -> str:
    """Gateway TOML for the simulated rig.

    The load cell's initial tare is the rig's frame weight. The gateway's staleness timeouts are
    in rig seconds. Lock-step: the rig's defaults (rig time waits for the slowest participant,
    so scheduling delay costs no rig time). Free-running above ``TIMEOUT_SPEED_SCALE``x they are
    stretched by ``speed / scale`` so that a few tens of ms of wall-time scheduling delay on a
    loaded machine is not a stale command (at 10x, 25 ms of wall time is the default 0.25 s TTL).
    """
    k = 1.0 if lockstep else max(1.0, speed / TIMEOUT_SPEED_SCALE)
    return ("# written by simrig bench\n[loadcell]\n"
            f"tare_kg = {rig.tare_kg}  # simulated guide frame + top drive\n"
            + ("[timeouts]  # the rig's defaults (lock-step)\n" if lockstep else
               f"[timeouts]  # defaults x {k:g} for speed {speed:g}\n")
            + f"watchdog_s = {0.5 * k:g}\ncommand_ttl_s = {0.25 * k:g}\nstatus_timeout_s = {0.1 * k:g}\n"
            f"future_tolerance_s = {0.1 * k:g}\n"
            + ("[lockstep]  # this gateway serves a simulated rig: honour its lock-step request\nallowed = true\n"
               if lockstep else "")
            + (BENCH_CIA402_TABLE if drives == "cia402" else ""))


#: ``--drives cia402``: wall-clock heartbeats of 1 s instead of 250 / 300 ms. The bench's four
#: processes share the machine's cores; a drive heartbeat thread starved for 0.3 s would be a
#: safe stop (docs/drives.md: a real drive's firmware does not starve).
BENCH_CIA402_TABLE = ("[drives.cia402]  # heartbeats on a shared, loaded machine\n"
                      "consumer_heartbeat_ms = 1000\nheartbeat_timeout_s = 1.0\n")


def _python_m(*args: str) -> list[str]:
    import sys

    return [sys.executable, "-m", *args]


def commands(opts: BenchOptions, run_dir: Path, can_port: int | None) -> dict[str, list[str]]:
    """The command line of each process (``can_port`` None: SocketCAN vcan0)."""
    if can_port is None:
        sim_bus = ["-i", "socketcan", "-c", VCAN]
        gw_bus = sim_bus
    else:
        sim_bus = ["--serve-can", f"127.0.0.1:{can_port}"]
        gw_bus = ["-i", "remote", "-c", f"ws://127.0.0.1:{can_port}/"]
    ep = opts.endpoint
    # Each child also gets its own time bound, so none outlives a bench that was SIGKILLed.
    slack_s = ProcessSet.WALL_SLACK_S + 2 * ProcessSet.STOP_GRACE_S
    wall_s = f"{opts.duration_s / opts.wall_speed + slack_s:.0f}"
    rig_s = f"{opts.duration_s + min(opts.pace, 300.0) * slack_s:.0f}"
    pace = "max" if not math.isfinite(opts.pace) else str(opts.pace)
    lockstep = ["--lockstep"] if opts.lockstep else []
    zargs = opts.zenoh_args
    if opts.lockstep and not {"--lease-ms", "--zenoh-config"} & set(zargs):
        # A hung peer is caught by the gateway's 1 s reply timeout already; the short default lease
        # would turn a loaded machine's scheduling stall into a lost link (tokens gone, halts).
        zargs = [*zargs, "--lease-ms", str(LOCKSTEP_LEASE_MS)]
    ctl = ["run", "-e", ep, *zargs, "--rig-id", opts.rig_id, "--exit-when-done", "--wall-duration", wall_s,
           "--max-resumes", str(BENCH_MAX_RESUMES), "--seeker", opts.seeker,
           "--wob0", str(opts.wob0_kg), "--rpm", str(opts.rpm), "--target-depth", str(opts.target_depth_m)]
    if opts.torque_limit_nm is not None:
        ctl += ["--torque-limit", str(opts.torque_limit_nm)]
    physical = opts.founder and opts.founder_mode == "physical"
    if opts.founder and opts.founder_mode == "measured":
        ctl += ["--founder-layer"]
    if opts.founder_mode not in FOUNDER_MODES:
        raise ConfigError(f"founder mode must be one of {', '.join(FOUNDER_MODES)}, got {opts.founder_mode!r}")
    if opts.warm_start:
        ctl += ["--warm-start"]
    if opts.formation_guard:
        ctl += ["--formation-guard"]
    if opts.objective is not None:
        ctl += ["--objective", opts.objective]
    if opts.lockstep:
        # The rig-time bound and the start in the controller itself: the same rig time every run
        # (an operator's cmd/program start would land at whatever rig time the wall clock says).
        ctl += ["--duration", str(opts.duration_s), "--start"]
    cmds = {
        "simrig": _python_m("simrig", "run", *sim_bus, *lockstep, "--speed", pace, "--formation", opts.formation,
                            "--founder" if physical else "--no-founder", "--seed", str(opts.seed),
                            "--duration", rig_s, "--drives", opts.drives,
                            *(f"--fault={spec}" for spec in opts.faults)),
        "gateway": _python_m("gateway", "run", *gw_bus, "-l", ep, *zargs, "--rig-id", opts.rig_id,
                             "--config", str(run_dir / "gateway.toml"), "--wall-duration", wall_s,
                             "--drives", opts.drives),
        "recorder": _python_m("gateway.telemetry", "record", "--rig-id", opts.rig_id, "-e", ep, *zargs,
                              "--out", str(run_dir / "recording.mcap"), "--cmd", "--quiet", "--wall-duration", wall_s),
        "controller": _python_m("controller", "--log-level", "INFO", *ctl, *opts.extra_controller_args),
        **({"web": _python_m("gateway.telemetry", "web", "--rig-id", opts.rig_id, "-e", ep, *zargs,
                             "--http", opts.web, "--wall-duration", wall_s)} if opts.web else {}),
        # The operator's start (cmd/program), confirmed through state/controller.
        "program": _python_m("controller", "program", "start", "-e", ep, *zargs, "--rig-id", opts.rig_id,
                             "--timeout", f"{ProcessSet.STARTUP_TIMEOUT_S:g}"),
    }
    if opts.lockstep:
        del cmds["program"]  # started by --start (above)
    return cmds


@dataclass
class BenchResult:
    """Where the run went and what it found."""

    run_dir: Path
    summary: dict[str, Any]
    exit_codes: dict[str, int | None]


def run_bench(opts: BenchOptions, out: TextIO, stop: threading.Event | None = None) -> BenchResult:
    """Run one bench experiment; ``stop`` (e.g. set by Ctrl-C) ends it early but cleanly."""
    validate_rig_id(opts.rig_id)
    endpoint_port(opts.endpoint)
    stop = stop or threading.Event()
    run_dir = make_run_dir(opts.out_dir)
    (run_dir / "gateway.toml").write_text(gateway_config_text(LabRigConfig(), opts.pace, opts.lockstep,
                                                                        opts.drives))
    use_vcan = opts.can == "vcan" or (opts.can == "auto" and vcan_available())
    can_port = None if use_vcan else free_port()
    cmds = commands(opts, run_dir, can_port)
    can_text = f"socketcan {VCAN}" if use_vcan else f"python-can-remote ws://127.0.0.1:{can_port}/"
    mode = "lock-step" if opts.lockstep else "free-running"
    out.write(f"bench: run folder {run_dir}, CAN {can_text}, Zenoh {opts.endpoint}, rig {opts.rig_id}, "
              f"{mode}, speed {'max' if not math.isfinite(opts.pace) else format(opts.pace, 'g') + 'x'}\n")
    out.flush()
    procs = ProcessSet(run_dir, RigKeys(opts.rig_id), opts.endpoint, out)
    process_faults: list[str] = []
    try:
        process_faults = procs.run(cmds, can_port, opts.duration_s, opts.wall_speed, stop,
                                   rig_bound=not opts.lockstep)
    except ConfigError as e:
        if "already in use" in str(e):
            raise
        # A process that did not come up: stop the rest, and still write what there is.
        logger.error("bench startup failed: %s", e)
        process_faults = [f"startup failed: {e}"]
    finally:
        procs.stop_all()
    process_faults += procs.exit_faults()
    out.write("\n")
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()}
    options["speed"] = "max" if not math.isfinite(opts.pace) else opts.pace
    meta = {"options": options, "can": "socketcan" if use_vcan else "remote", "exit_codes": procs.exit_codes(),
            "started_utc": run_dir.name, "wall_s": round(procs.wall_s, 2)}
    summary = finish(run_dir, meta, process_faults, out, trim=opts.lockstep)
    return BenchResult(run_dir, summary, procs.exit_codes())


def finish(run_dir: Path, meta: dict[str, Any], process_faults: list[str], out: TextIO,
           trim: bool = False) -> dict[str, Any]:
    """Export CSV, plot, summarise (each step runs even if an earlier one failed).

    ``trim`` (lock-step): ``run.csv`` ends at the controller's DONE (see :func:`trim_at_done`).
    """
    rec = run_dir / "recording.mcap"
    csv_path, png = run_dir / "run.csv", run_dir / "run.png"
    faults = list(process_faults)
    if not rec.exists():
        faults.append("no recording written")
    else:
        for what, args in (("export", ["export", str(rec), "--csv", str(csv_path)]),
                           ("plot", ["plot", str(rec), "--png", str(png)])):
            code = ProcessSet.run_tool(_python_m("gateway.telemetry", *args), run_dir / f"{what}.log")
            if code != 0:
                faults.append(f"telemetry {what} exited with {code} (see {what}.log)")
            if what == "export" and trim and code == 0 and csv_path.exists():
                meta["trimmed_at_t_s"] = trim_at_done(csv_path)
    if csv_path.exists():
        summary = summarize(csv_path, meta, faults)
    else:
        summary = {"rop_initial_m_h": None, "rop_final_m_h": None, "wob0_initial_kg": None,
                   "wob0_final_kg": None, "faults": faults, "meta": meta}
    write_summary(run_dir, summary)
    out.write(format_summary(summary))
    out.write(f"bench: results in {run_dir}\n")
    out.flush()
    return summary


def add_bench_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bench`` on the simrig command line."""
    d = BenchOptions()
    p = subparsers.add_parser("bench", help="three-process bench: simrig + gateway + controller, recorded",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--formation", choices=("A", "B", "AB"), type=str.upper, default=d.formation,
                   help="rock: concrete A, B, or AB (20 cm A over 40 cm B); default A")
    p.add_argument("--founder", nargs="?", const="physical", default="physical", choices=FOUNDER_MODES,
                   help="founder layer (Article 2 Eq. 17): physical (default; the simulated bit drills slower) or "
                        "measured (the thesis: the rig drills at the raw ROP, the controller sees the reduced one)")
    p.add_argument("--no-founder", dest="founder", action="store_const", const="off", help="no founder layer")
    p.add_argument("--torque-limit", type=float, default=None, metavar="NM",
                   help="torque constraint of the seeker, N.m (Article 2 experiment 2: 4.5)")
    p.add_argument("--seeker", choices=("wob", "wob_rpm"), default=d.seeker, help="WOB-only or WOB+RPM seeker")
    p.add_argument("--wob0", type=float, default=d.wob0_kg, metavar="KG", help="starting WOB0 (default 15 kg)")
    p.add_argument("--rpm", type=float, default=d.rpm, help="RPM / RPM0 (default 200)")
    p.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=d.lockstep,
                   help="lock-step rig time (default): each step waits for gateway and controller, real "
                        "gateway timeouts, deterministic per --seed; --no-lockstep free-runs at --speed")
    p.add_argument("--speed", type=parse_speed, default=None,
                   help=f"rig time per wall time: max (lock-step default: as fast as answered) or N "
                        f"(free-running default {FREE_RUN_SPEED:g})")
    p.add_argument("--duration", type=positive_float, default=d.duration_s, metavar="RIG_S",
                   help=f"bound of the run in seconds of rig time (default {d.duration_s:g} s; the target depth "
                        "usually ends it first)")
    p.add_argument("--target-depth", type=float, default=d.target_depth_m, metavar="M",
                   help="depth below the tag point at which drilling stops (default 0.5 m)")
    p.add_argument("--out", type=Path, default=d.out_dir, help="folder for run folders (default runs)")
    add_zenoh_arguments(p)
    # -l/--listen: where the bench's gateway listens (the others connect there); --endpoint is its old name.
    p.add_argument("--endpoint", dest="listen", action="append", help=argparse.SUPPRESS)
    p.add_argument("--rig-id", default=d.rig_id, help="rig id (default sim0)")
    p.add_argument("--seed", type=int, default=d.seed, help="sensor-noise seed of the simrig (default 0)")
    p.add_argument("--can", choices=("auto", "vcan", "remote"), default=d.can,
                   help="CAN transport: auto (vcan0 if present, else python-can-remote), vcan, remote")
    add_fault_argument(p)
    p.add_argument("--web", default=d.web, metavar="HOST:PORT",
                   help=f"live dashboard address (default {d.web}; port 0: any free port)")
    p.add_argument("--no-web", dest="web", action="store_const", const=None, help="no live dashboard")
    p.add_argument("--warm-start", action="store_true",
                   help="controller warm start: WOB step test inside the limits, ES from the fitted optimum")
    p.add_argument("--objective", choices=("rop_mu_wob", "mse", "rop_over_mse"), default=None,
                   help="controller objective (default: rop_mu_wob for wob, mse for wob_rpm)")
    p.add_argument("--formation-guard", action="store_true",
                   help="controller formation-change guard (try with --formation AB --wob0 28)")
    p.add_argument("--drives", choices=("rigbus", "cia402"), default=d.drives,
                   help="drive profile of the simrig and the gateway: rigbus (rig.dbc frames, default) or cia402 "
                        "(CANopen CiA 402 drives, nodes 2 and 3)")
    p.set_defaults(func=bench_command)
    return p


def bench_command(ns: argparse.Namespace) -> int:
    """``simrig bench``: 0 when the controller finished its program without faults, else 1."""
    import signal
    import sys

    if len(ns.listen) > 1:
        raise ConfigError("simrig bench: one -l/--listen endpoint (the gateway's), got " + ", ".join(ns.listen))
    endpoint = ns.listen[0] if ns.listen else DEFAULT_ENDPOINT
    opts = BenchOptions(formation=ns.formation, founder=ns.founder != "off",
                        founder_mode=ns.founder if ns.founder != "off" else "physical", torque_limit_nm=ns.torque_limit,
                        seeker=ns.seeker, wob0_kg=ns.wob0, rpm=ns.rpm, speed=ns.speed, duration_s=ns.duration,
                        target_depth_m=ns.target_depth, out_dir=ns.out, endpoint=endpoint, rig_id=ns.rig_id,
                        seed=ns.seed, can=ns.can, faults=list(ns.fault), zenoh_args=child_zenoh_args(ns),
                        warm_start=ns.warm_start, formation_guard=ns.formation_guard, lockstep=ns.lockstep,
                        web=ns.web, objective=ns.objective, drives=ns.drives)
    FaultSchedule.parse(opts.faults)  # a bad spec is a one-line error before any process starts
    if not ns.lockstep and ns.speed is not None and not math.isfinite(ns.speed):
        raise ConfigError("--speed max needs lock-step (drop --no-lockstep)")
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        logger.warning("signal %d: stopping the bench", signum)
        stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = run_bench(opts, sys.stdout, stop)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return 0 if result.summary.get("final_phase") == "done" and not result.summary.get("faults") else 1
