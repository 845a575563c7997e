"""The gateway's Zenoh entities: what it publishes, subscribes, answers and declares alive.

:class:`GatewayEndpoints` declares, for one rig's keys (``docs/contract.md``):

* publishers ``meas`` (an advanced publisher with a bounded cache, so subscribers recover a
  partition) and ``state/gateway``;
* a subscriber per command key (``cmd/hoist`` ... ``cmd/program``), the ``lockstep/controller``
  subscriber and a liveliness subscriber on ``alive/controller``;
* the ``config/gateway`` and ``tare`` queryables, and the ``alive/gateway`` token.

Zenoh callbacks run on Zenoh's threads: the handlers given here must only enqueue (the bridge's
control thread does the work).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext

from gateway.commands import CommandKind
from gateway.config import PublishConfig
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING


@dataclass(frozen=True)
class Handlers:
    """The callbacks of the declared entities (called on Zenoh threads: enqueue only)."""

    command: Callable[[CommandKind], Callable[[zenoh.Sample], None]]  # a subscriber callback per kind
    config_query: Callable[[zenoh.Query], None]
    tare_query: Callable[[zenoh.Query], None]
    step_reply: Callable[[bytes], None]
    controller_alive: Callable[[bool], None]  # alive/controller appeared (True) or went (False)


class GatewayEndpoints:
    """Declared on :meth:`declare`, undeclared on :meth:`undeclare`."""

    def __init__(self, session: zenoh.Session, keys: RigKeys, publish: PublishConfig, meas_rate_hz: float) -> None:
        """``meas_rate_hz``: ``meas`` samples per rig second (one per RIG_CLOCK cycle of the DBC), sizes the cache."""
        self.session, self.keys, self.publish, self.meas_rate_hz = session, keys, publish, meas_rate_hz
        self._declared: list[Any] = []
        #: The ``alive/gateway`` liveliness token: while it is declared, others see the gateway up.
        self.alive_token: Any = None
        self._meas: Any = None
        self._state: Any = None

    def declare(self, handlers: Handlers) -> None:
        s, k = self.session, self.keys
        enc = zenoh.Encoding(ENCODING)
        self._meas = self._declare_meas_publisher(enc)
        self._state = s.declare_publisher(k.state_gateway, encoding=enc,
                                          congestion_control=zenoh.CongestionControl.DROP)
        for kind in CommandKind:
            self._declared.append(s.declare_subscriber(getattr(k, f"cmd_{kind.value}"), handlers.command(kind)))
        self._declared.append(s.declare_queryable(k.config_gateway, handlers.config_query))
        self._declared.append(s.declare_queryable(k.tare, handlers.tare_query))
        self._declared.append(s.declare_subscriber(
            k.lockstep_controller, lambda sample: handlers.step_reply(sample.payload.to_bytes())))
        self._declared.append(s.liveliness().declare_subscriber(
            k.alive_controller, lambda sample: handlers.controller_alive(sample.kind == zenoh.SampleKind.PUT),
            history=True))
        self.alive_token = s.liveliness().declare_token(k.alive_gateway)

    def _declare_meas_publisher(self, enc: zenoh.Encoding) -> Any:
        """The ``meas`` publisher: with a bounded cache of past samples, so subscribers recover a partition.

        The cache (``publish.meas_history_s`` at ``meas_rate_hz``) answers the queries of advanced subscribers
        (``python -m gateway.telemetry record``) that detected a gap through the heartbeat; plain
        subscribers see an ordinary publisher. A cache of 0 declares a plain publisher.
        """
        samples = int(round(self.publish.meas_history_s * self.meas_rate_hz))
        if samples <= 0:
            return self.session.declare_publisher(self.keys.meas, encoding=enc,
                                                  congestion_control=zenoh.CongestionControl.DROP, express=True)
        return zenoh.ext.declare_advanced_publisher(
            self.session, self.keys.meas, encoding=enc, congestion_control=zenoh.CongestionControl.DROP,
            express=True, cache=zenoh.ext.CacheConfig(max_samples=samples),
            sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=self.publish.miss_heartbeat_s),
            publisher_detection=True,
        )

    def put_meas(self, payload: bytes) -> None:
        self._meas.put(payload)

    def put_state(self, payload: bytes) -> None:
        self._state.put(payload)

    def undeclare(self) -> None:
        for entity in [*self._declared, self.alive_token, self._meas, self._state]:
            if entity is not None:
                entity.undeclare()
        self._declared.clear()
        self.alive_token = self._meas = self._state = None
