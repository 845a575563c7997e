"""The gateway's ``meas`` history cache holds ``publish.meas_history_s`` of rig time, no more, no less.

A recorder that joins late (or after a partition) gets the cached samples from the gateway's
advanced publisher: with a 1 s history at the DBC's 50 Hz RIG_CLOCK, exactly the last 50 ``meas``
in order. Real Zenoh sessions, the real gateway and simulated rig on a virtual CAN bus.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import zenoh
import zenoh.ext
from gateway_rig import RigHarness

from gateway.config import GatewayConfig, PublishConfig
from gateway.contract.payloads import Measurement


def test_a_late_advanced_subscriber_gets_exactly_the_configured_history() -> None:
    cfg = replace(GatewayConfig(), publish=PublishConfig(meas_history_s=1.0))
    rig = RigHarness(cfg)
    got: list[int] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got.append(Measurement.from_payload(sample.payload.to_bytes()).seq)

    try:
        rig.step(200)  # 4 rig s of meas: more than the cache holds
        last = rig.gateway.core.meas_seq
        sub = zenoh.ext.declare_advanced_subscriber(
            rig.client, rig.keys.meas, on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with lock:
                if len(got) >= 50:
                    break
            time.sleep(0.02)
        time.sleep(0.3)  # anything beyond the cache would have arrived by now
        sub.undeclare()
    finally:
        rig.close()
    with lock:
        seqs = list(got)
    assert len(seqs) == 50, seqs
    assert seqs == list(range(seqs[0], seqs[0] + 50)) and seqs[-1] in (last, last - 1), (seqs, last)
