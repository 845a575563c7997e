"""``python -m controller program start|stop``: the operator's start and stop of the drilling program.

Publishes ``rig/<id>/cmd/program`` ``{action, seq, t}`` stamped with the rig time of the newest
``meas`` (else of ``state/controller``) and re-sends it, with a fresh ``t`` and a higher ``seq``,
until ``state/controller`` confirms: ``start`` has left WAIT_START, ``stop`` is pulling off,
stopping rotation or DONE. Bounded by ``--timeout`` (wall seconds); on a secure rig use the
``operator`` identity's Zenoh config (the only one, besides nobody, that may publish it).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from typing import Any

import zenoh

from gateway.contract.cli_options import (
    add_zenoh_arguments,
    make_config,
    positive_float,
    resolve_config_file,
    zenoh_error_text,
)
from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import DEFAULT_RIG_ID, RigKeys
from gateway.contract.payloads import ENCODING, ProgramAction, ProgramCommand, telemetry

logger = logging.getLogger(__name__)

#: Endpoint used when neither ``-e``/``-l`` nor ``--zenoh-config`` says where the rig is.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
#: Wall time between re-sends while waiting for the controller to confirm, s.
RESEND_S = 0.5
#: ``state/controller`` phases that confirm each action.
_CONFIRMED: dict[ProgramAction, Any] = {
    ProgramAction.START: lambda phase: phase != "wait_start",
    ProgramAction.STOP: lambda phase: phase in ("pull_off", "stop_rotation", "done"),
}


def add_program_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``program`` subcommand."""
    p = subparsers.add_parser("program", help="operator: start or stop the drilling program (cmd/program)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=[a.value for a in ProgramAction], help="start or stop")
    p.add_argument("--rig-id", default=DEFAULT_RIG_ID, help=f"rig id (default {DEFAULT_RIG_ID})")
    p.add_argument("--timeout", type=positive_float, default=20.0, metavar="WALL_S",
                   help="wall seconds to wait for the controller's state and its confirmation (default 20)")
    add_zenoh_arguments(p)
    p.set_defaults(func=program_command)
    return p


class _RigView:
    """The newest rig time and ``state/controller`` seen (Zenoh callbacks write, the CLI reads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.meas_t: float | None = None
        self.state: dict[str, Any] | None = None
        self.changed = threading.Event()

    def on_meas(self, sample: zenoh.Sample) -> None:
        try:
            t = telemetry(sample.payload.to_bytes()).get("t")
        except PayloadError:
            return
        if isinstance(t, (int, float)) and not isinstance(t, bool):
            with self.lock:
                self.meas_t = float(t)

    def on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = telemetry(sample.payload.to_bytes())
        except PayloadError:
            return
        with self.lock:
            self.state = state
        self.changed.set()

    def snapshot(self) -> tuple[float | None, dict[str, Any] | None]:
        with self.lock:
            t = self.meas_t
            if t is None and self.state is not None and isinstance(self.state.get("t"), (int, float)):
                t = float(self.state["t"])
            return t, self.state


def send_program_command(session: zenoh.Session, keys: RigKeys, action: ProgramAction, timeout_s: float) -> str:
    """Publish ``action`` until the controller's state confirms it; return the confirmed phase.

    Raises :class:`ConfigError` when no controller state arrives, when there is nothing to start
    (the program already left WAIT_START), or when no confirmation comes within ``timeout_s``.
    """
    view = _RigView()
    subs = [session.declare_subscriber(keys.meas, view.on_meas),
            session.declare_subscriber(keys.state_controller, view.on_state)]
    pub = session.declare_publisher(keys.cmd_program, encoding=ENCODING,
                                    congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + timeout_s
    try:
        if not view.changed.wait(timeout_s):
            raise ConfigError(f"no controller state on {keys.state_controller} within {timeout_s:g} s "
                              "(is `python -m controller run` up, and this the right rig id and endpoint?)")
        _, state = view.snapshot()
        assert state is not None
        phase = str(state.get("phase"))
        if _CONFIRMED[action](phase):
            if action is ProgramAction.STOP:
                return phase
            raise ConfigError(f"the controller is in phase {phase}, not wait_start: nothing to start "
                              "(restart the controller for a new program)")
        # Milliseconds since the epoch: above any seq of an earlier invocation of this tool.
        seq = time.time_ns() // 1_000_000
        for _ in range(int(timeout_s / RESEND_S) + 2):
            t, _ = view.snapshot()
            if t is not None:
                pub.put(ProgramCommand(action, seq, t).to_payload())
                logger.info("sent cmd/program %s seq %d t %.3f", action.value, seq, t)
                seq += 1
            view.changed.clear()
            wait_until = min(deadline, time.monotonic() + RESEND_S)
            while time.monotonic() < wait_until:
                view.changed.wait(max(0.0, wait_until - time.monotonic()))
                view.changed.clear()
                _, state = view.snapshot()
                assert state is not None
                if _CONFIRMED[action](str(state.get("phase"))):
                    return str(state["phase"])
            if time.monotonic() >= deadline:
                break
        reject = state.get("program_reject") if state else ""
        raise ConfigError(f"the controller did not confirm {action.value} within {timeout_s:g} s "
                          f"(phase {state.get('phase') if state else '?'}"
                          f"{'; last rejection: ' + str(reject) if reject else ''})")
    finally:
        pub.undeclare()
        for sub in subs:
            sub.undeclare()


def program_command(args: argparse.Namespace) -> int:
    """``controller program start|stop``: 0 once the controller confirmed, 1 on any error."""
    connect = list(args.connect or [])
    config_file = resolve_config_file(args.zenoh_config)
    if not connect and not args.listen and not config_file:
        connect = [DEFAULT_CONNECT]
    keys = RigKeys(args.rig_id)
    conf = make_config(mode=args.mode, connect=connect, listen=args.listen, config_file=config_file,
                       multicast_scouting=args.multicast_scouting, lease_ms=args.lease_ms)
    try:
        with zenoh.open(conf) as session:
            phase = send_program_command(session, keys, ProgramAction(args.action), args.timeout)
    except zenoh.ZError as e:
        raise ConfigError(f"cannot open a Zenoh session: {zenoh_error_text(e)}") from e
    sys.stdout.write(f"{keys.cmd_program} {args.action}: controller in phase {phase}\n")
    return 0
