"""Small Zenoh clients of the secure fleet test, run as processes inside the test's namespaces.

    python -m tests.support.fleet_clients send   --config F --rig rig2 --keys hoist,topdrive ...
    python -m tests.support.fleet_clients watch  --config F --rig rig2 --duration S
    python -m tests.support.fleet_clients remote --config F --duration S

``send`` is the attacker (or, with the rig's own controller identity, the positive control): it
opens a session with ``--config``, reads the target rig's time from ``meas`` through
``--clock-config`` (a session allowed to read that rig), and publishes real, well-formed, fresh
commands (stamped with that rig time, rising ``seq``) on ``rig/<rig>/cmd/<key>`` for
``--duration`` wall seconds. ``--probe ENDPOINT`` first tries to open the ``--config`` identity at
another router and reports whether it was let in. ``watch`` records, on the target rig's own
router, every ``cmd/**`` sample that arrives and every ``state/gateway`` report. ``remote`` counts
``rig/*/meas`` per rig and lists the ``rig/*/alive/**`` liveliness tokens. Every output line is
one JSON object, flushed.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import (
    EstopCommand,
    HoistCommand,
    HoistMode,
    Measurement,
    ProgramAction,
    ProgramCommand,
    ResetCommand,
    TopdriveCommand,
    telemetry,
)

_LOCK = threading.Lock()
BLOCK = zenoh.CongestionControl.BLOCK
#: Commanded motion: hoist down (+) at 20 mm/s, autodriller 5 kg WOB, top drive 60 rpm.
VELOCITY_M_S = 0.02
WOB_KG = 5.0
RPM = 60.0


def out(**row: Any) -> None:
    with _LOCK:
        sys.stdout.write(json.dumps(row) + "\n")
        sys.stdout.flush()


def _config(path: str, endpoint: str | None = None) -> zenoh.Config:
    conf = zenoh.Config.from_file(path)
    if endpoint is not None:
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return conf


class RigClock:
    """The newest ``meas.t`` of a rig, as a controller would stamp its commands with it."""

    def __init__(self, session: zenoh.Session, keys: RigKeys) -> None:
        self.t: float | None = None
        self._sub = session.declare_subscriber(keys.meas, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.t = Measurement.from_payload(sample.payload.to_bytes()).t

    def wait(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while self.t is None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.t is not None


def _payload(key: str, seq: int, t: float) -> bytes:
    if key == "hoist":  # alternate velocity (direct) and WOB (the gateway's autodriller) setpoints
        cmd = HoistCommand(HoistMode.VELOCITY, seq, t, velocity_m_s=VELOCITY_M_S) if seq % 2 else \
            HoistCommand(HoistMode.WOB, seq, t, wob_kg=WOB_KG)
        return cmd.to_payload()
    if key == "topdrive":
        return TopdriveCommand(RPM, seq, t).to_payload()
    if key == "program":
        return ProgramCommand(ProgramAction.START, seq, t).to_payload()
    if key == "estop":
        return EstopCommand(True, seq, t).to_payload()
    if key == "reset":
        return ResetCommand(seq, t).to_payload()
    raise SystemExit(f"error: unknown command key {key!r}")


def send(args: argparse.Namespace) -> int:
    if args.probe:
        try:
            zenoh.open(_config(args.config, args.probe)).close()
            out(probe=args.probe, opened=True)
        except zenoh.ZError as e:
            out(probe=args.probe, opened=False, error=str(e)[:200])
    keys = RigKeys(args.rig)
    session = zenoh.open(_config(args.config))
    clock_session = zenoh.open(_config(args.clock_config, args.clock_endpoint)) if args.clock_config else session
    clock = RigClock(clock_session, keys)
    if not clock.wait(30.0):
        out(error=f"no meas of {args.rig} to stamp commands with")
        return 1
    out(ready=True, t=clock.t)
    wanted = args.keys.split(",")
    # Rare keys (program, estop, reset) every 0.2 s; motion keys every 20 ms, like a controller.
    sent = dict.fromkeys(wanted, 0)
    seq = int(time.time() * 1000)  # above anything accepted before
    start = time.monotonic()
    end = start + args.duration
    tick = 0
    while time.monotonic() < end:
        for key in wanted:
            if key in ("program", "estop", "reset") and tick % 10:
                continue
            seq += 1
            assert clock.t is not None
            session.put(f"{keys.root}/cmd/{key}", _payload(key, seq, clock.t), congestion_control=BLOCK)
            sent[key] += 1
        tick += 1
        time.sleep(0.02)
    out(sent=sent, t_end=clock.t)
    if clock_session is not session:
        clock_session.close()
    session.close()
    return 0


def watch(args: argparse.Namespace) -> int:
    keys = RigKeys(args.rig)
    session = zenoh.open(_config(args.config))

    def on_cmd(sample: zenoh.Sample) -> None:
        out(cmd=str(sample.key_expr), wall=time.time())

    def on_state(sample: zenoh.Sample) -> None:
        s = telemetry(sample.payload.to_bytes())
        c = s["counters"]
        out(state=s["state"], wall=time.time(), t=s["t"], accepted=sum(c["commands_accepted"].values()),
            rejected=int(c["commands_rejected_total"]), reasons=[str(x) for x in s.get("reasons") or []])

    subs = [session.declare_subscriber(f"{keys.root}/cmd/**", on_cmd),
            session.declare_subscriber(keys.state_gateway, on_state)]
    out(ready=True)
    time.sleep(args.duration)
    for sub in subs:
        sub.undeclare()
    session.close()
    return 0


def remote(args: argparse.Namespace) -> int:
    session = zenoh.open(_config(args.config))
    counts: dict[str, int] = {}

    def on(sample: zenoh.Sample) -> None:
        rig = str(sample.key_expr).split("/")[1]
        with _LOCK:
            counts[rig] = counts.get(rig, 0) + 1

    sub = session.declare_subscriber("rig/*/meas", on)
    out(ready=True)
    end = time.monotonic() + args.duration
    while time.monotonic() < end:
        tokens = sorted(str(r.ok.key_expr) for r in session.liveliness().get("rig/*/alive/**", timeout=2.0) if r.ok)
        with _LOCK:
            snapshot = dict(counts)
        out(wall=time.time(), counts=snapshot, alive=tokens)
        time.sleep(0.5)
    sub.undeclare()
    session.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.support.fleet_clients")
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("send")
    p.add_argument("--config", required=True)
    p.add_argument("--clock-config")
    p.add_argument("--clock-endpoint")
    p.add_argument("--rig", required=True)
    p.add_argument("--keys", default="hoist,topdrive")
    p.add_argument("--duration", type=float, default=3.0)
    p.add_argument("--probe")
    p.set_defaults(func=send)
    for name, func in (("watch", watch), ("remote", remote)):
        p = sub.add_parser(name)
        p.add_argument("--config", required=True)
        p.add_argument("--rig", default="")
        p.add_argument("--duration", type=float, default=60.0)
        p.set_defaults(func=func)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
