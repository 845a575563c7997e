"""A contract-only rig client for process tests, and the gateway/simrig process command lines.

:class:`RigClient` knows only the Zenoh contract (keys, typed payloads): it subscribes ``meas``
and ``state/gateway`` and publishes hoist/top-drive commands stamped with the rig time of the
latest ``meas``. Every wait is bounded in rig time and in wall time.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from gateway.contract.cli_options import make_config
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, HoistCommand, HoistMode, Measurement, TopdriveCommand, telemetry
from tests.support.procs import Proc


def spawn_python(args: list[str], log: Path) -> Proc:
    """``python ARGS`` with its output in ``log``'s folder (named after it)."""
    return Proc.spawn(log.stem, [sys.executable, *args], log.parent)


def gateway_args(can_url: str, endpoint: str, *extra: str) -> list[str]:
    """``python -m gateway run`` on a python-can-remote bus, listening on ``endpoint``."""
    return ["-m", "gateway", "run", "-i", "remote", "-c", can_url, "-l", endpoint, *extra]


class RigClient:
    """Subscribes meas/state, publishes commands stamped with rig time."""

    def __init__(self, endpoint: str, rig_id: str = "sim0") -> None:
        self.keys = RigKeys(rig_id)
        self.session = zenoh.open(make_config(connect=[endpoint]))
        self.meas: list[Measurement] = []
        self.states: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        self.subs = [self.session.declare_subscriber(self.keys.meas, self._on_meas),
                     self.session.declare_subscriber(self.keys.state_gateway, self._on_state)]
        self.seq = 0

    def _on_meas(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.meas.append(Measurement.from_payload(sample.payload.to_bytes()))

    def _on_state(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.states.append(telemetry(sample.payload.to_bytes()))

    @property
    def t(self) -> float:
        """Rig time of the latest ``meas``, s (0 before the first)."""
        return self.meas[-1].t if self.meas else 0.0

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)

    def hoist(self, mode: HoistMode, value: float | None = None) -> None:
        self.seq += 1
        cmd = HoistCommand(mode, self.seq, self.t, wob_kg=value if mode is HoistMode.WOB else None,
                           velocity_m_s=value if mode is HoistMode.VELOCITY else None)
        self.put(self.keys.cmd_hoist, cmd.to_payload())

    def topdrive(self, rpm: float) -> None:
        self.seq += 1
        self.put(self.keys.cmd_topdrive, TopdriveCommand(rpm, self.seq, self.t).to_payload())

    def run_until(self, condition: Callable[[], bool], rig_s: float, every: Callable[[], None] | None = None,
                  period_rig_s: float = 0.1, wall_s: float = 60.0) -> None:
        """Call ``every`` each ``period_rig_s`` of rig time until ``condition`` (bounded by rig and wall time)."""
        t_end = self.t + rig_s
        wall_end = time.monotonic() + wall_s
        next_t = self.t
        while time.monotonic() < wall_end:
            if condition():
                return
            if self.meas and self.t >= t_end:
                break
            if every is not None and self.meas and self.t >= next_t:
                every()
                next_t = self.t + period_rig_s
            time.sleep(0.001)
        raise AssertionError(f"condition not met within {rig_s} s rig time (now t={self.t})")

    def drill_and_hold(self, wob_kg: float, rpm: float, active_s: float, tag_rig_s: float = 30.0) -> Callable[[], None]:
        """Lower until the bit tags (filtered WOB > 3 kg), then hold ``wob_kg`` at ``rpm`` until the
        gateway has been ACTIVE for ``active_s`` rig seconds without a break; returns the ``hold``
        callable (one WOB + RPM command) for the caller to keep the rig drilling."""

        def lower() -> None:
            self.hoist(HoistMode.VELOCITY, 0.004)
            self.topdrive(rpm)

        self.run_until(lambda: self.meas[-1].wob_filt_kg > 3.0, rig_s=tag_rig_s, every=lower)

        def hold() -> None:
            self.hoist(HoistMode.WOB, wob_kg)
            self.topdrive(rpm)

        t0 = self.t

        def active_for_s() -> float:
            """Rig seconds since the last sample that was not ACTIVE (a starved client trips the watchdog)."""
            last_other = next((m.t for m in reversed(self.meas) if m.state != "ACTIVE"), t0)
            return self.t - max(last_other, t0)

        self.run_until(lambda: active_for_s() >= active_s, rig_s=120.0, every=hold, period_rig_s=0.05)
        return hold

    def last_state(self) -> dict[str, Any]:
        with self.lock:
            return self.states[-1]

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.session.close()
