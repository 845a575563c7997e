"""Real-time factor of the simulated lab rig at 50 Hz in one process (physics, and the CAN node).

Prints rig seconds per wall second for: a trivial baseline loop (one no-op method call and a
few float operations per step, the floor any Python plant pays), the LabRig physics drilling on
bottom, the physics plus a ``state`` snapshot every step (what an in-process ES loop reads), and
the SimRigNode on a python-can virtual bus (codec, counters, CRC, six frames per step). Ratios
are against the baseline measured in the same run. Target: physics ≥ 500× real time.

    .venv/bin/python benchmarks/simrig_rtf.py [--rig-seconds 600]
"""

from __future__ import annotations

import argparse
import time
import uuid
from collections.abc import Callable

import can

from simrig.bitrock import CM_MIN_TO_M_S
from simrig.node import SimRigNode
from simrig.plant import LabRig, LabRigConfig

DT_S = 0.02
TARGET_RTF = 500.0


class _Baseline:
    """A plant that does almost nothing: the cost of the loop and one method call."""

    def __init__(self) -> None:
        self.x = 0.0
        self.v = 0.0

    def step(self, dt_s: float) -> None:
        self.v += (1.0 - self.v) * 0.1
        self.x += self.v * dt_s


def _drilling_rig() -> LabRig:
    rig = LabRig(LabRigConfig(initial_block_pos_m=0.85), rng=0)
    rig.enable_hoist(True)
    rig.enable_topdrive(True)
    rig.set_rpm(200.0)
    rig.set_hoist_velocity(3.0 * CM_MIN_TO_M_S)  # ≈ 15 kg: 600 s drill 30 cm of the 60 cm block
    for _ in range(2000):  # tag the rock and settle on bottom
        rig.step(DT_S)
    return rig


def _rtf(steps: int, body: Callable[[int], None]) -> float:
    start = time.perf_counter()
    body(steps)
    wall = time.perf_counter() - start
    return steps * DT_S / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig-seconds", type=float, default=600.0, help="rig time per physics measurement")
    ns = parser.parse_args()
    steps = round(ns.rig_seconds / DT_S)

    base = _Baseline()

    def baseline(n: int) -> None:
        for _ in range(n):
            base.step(DT_S)

    rig = _drilling_rig()

    def physics(n: int) -> None:
        step = rig.step
        for _ in range(n):
            step(DT_S)

    rig2 = _drilling_rig()

    def physics_state(n: int) -> None:
        for _ in range(n):
            rig2.step(DT_S)
            _ = rig2.state.hookload_kg

    channel = f"simrig-bench-{uuid.uuid4().hex[:8]}"
    node_steps = max(500, steps // 20)
    with can.Bus(interface="virtual", channel=channel) as node_bus, \
            can.Bus(interface="virtual", channel=channel) as sink:
        node = SimRigNode(node_bus, _drilling_rig())

        def node_loop(n: int) -> None:
            for i in range(n):
                node.step()
                if i % 50 == 0:  # keep the listener's queue short, like a real consumer
                    for _ in range(10_000):
                        if sink.recv(timeout=0.0) is None:
                            break

        rtf_node = _rtf(node_steps, node_loop)

    rtf_base = _rtf(steps, baseline)
    rtf_phys = _rtf(steps, physics)
    rtf_state = _rtf(steps, physics_state)
    assert rig.state.on_bottom and not rig.state.stall, "the benchmark rig must be drilling"

    print(f"simrig real-time factor at 50 Hz ({ns.rig_seconds:g} s of rig time per run, one process)")
    print(f"{'loop':<36} {'rig s / wall s':>15} {'us / step':>10} {'vs baseline':>12}")
    for name, rtf in (("baseline (no-op plant)", rtf_base), ("LabRig.step (drilling)", rtf_phys),
                      ("LabRig.step + state snapshot", rtf_state), ("SimRigNode.step (virtual bus)", rtf_node)):
        print(f"{name:<36} {rtf:>15,.0f} {DT_S / rtf * 1e6:>10.1f} {rtf / rtf_base:>12.3f}")
    verdict = "meets" if rtf_phys >= TARGET_RTF else "MISSES"
    print(f"physics {verdict} the {TARGET_RTF:.0f}x target ({rtf_phys / TARGET_RTF:.1f}x the target)")


if __name__ == "__main__":
    main()
