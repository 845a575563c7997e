"""The gateway's published reports: ``state/gateway`` and ``config/gateway``.

Built from the gateway's parts as the contract's typed classes
(:class:`~gateway.contract.reports.GatewayStatus`, :class:`~gateway.contract.reports.GatewayConfigReport`);
no I/O here. ``docs/gateway.md`` documents every field.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import can
import zenoh

from gateway import __version__
from gateway.contract.keys import CONTRACT_VERSION
from gateway.contract.reports import CanStatus, GatewayConfigReport, GatewayStatus, WatchdogStatus
from gateway.contract.states import GatewayState
from gateway.control import WATCHED_FRAMES

if TYPE_CHECKING:
    from gateway.bridge import Gateway

#: Frames whose age ``state/gateway`` reports.
REPORTED_AGES = (*WATCHED_FRAMES, "RIG_CLOCK", "INTERLOCKS")


def config_report(gw: Gateway) -> dict[str, Any]:
    """``config/gateway``: versions, DBC hash and the whole rig config."""
    return GatewayConfigReport(
        rig_id=gw.cfg.rig_id,
        contract_version=CONTRACT_VERSION,
        gateway_version=__version__,
        zenoh_version=str(getattr(zenoh, "__version__", "")),
        python_can_version=str(can.__version__),
        dbc_sha256=gw.codec.dbc_sha256,
        dbc_file=gw.codec.dbc_path.name,
        bus=gw.bus_description,
        extra={k: v for k, v in gw.cfg.as_dict().items() if k != "rig_id"},
    ).to_map()


def state_report(gw: Gateway, seq: int) -> dict[str, Any]:
    """``state/gateway``: state, reasons, watchdog, CAN link, frame ages, counters."""
    core, d = gw.core, gw.core.decision
    age = None
    if core.hoist_cmd_time_s is not None and core.rig_time_s is not None:
        age = core.rig_time_s - core.hoist_cmd_time_s
    cmd = core.hoist_cmd
    return GatewayStatus(
        t=core.rig_time_s if core.rig_time_s is not None else 0.0,
        seq=seq,
        wall_t=time.time(),
        state=str(d.state),
        phase=str(d.phase),
        reasons=list(d.reasons),
        watchdog=WatchdogStatus(hoist_cmd_age_s=age, timeout_s=gw.cfg.timeouts.watchdog_s,
                                tripped="watchdog" in d.reasons),
        can=CanStatus(link_up=core.link_up, channel=gw.link.channel_info or gw.bus_description,
                      clock_source=gw.clock.source.value, backoff_s=gw.link.backoff_s,
                      reconnects=gw.health.reconnects, open_failures=gw.link.open_failures),
        can_outages=gw.health.outages_snapshot(),
        frame_ages_s={name: core.frame_age_s(name) for name in REPORTED_AGES},
        counters={**gw.health.snapshot(), "dropped_events": gw.dropped_events,
                  "dropped_estop_events": gw.estops.dropped,
                  "estop_superseded": gw.estops.superseded, "counter_resyncs": gw.rx.resyncs,
                  "counter_too_fast": gw.rx.too_fast},
        hoist_mode=str(cmd.mode) if cmd is not None and d.state is GatewayState.ACTIVE else "",
        wob_setpoint_kg=cmd.wob_kg if cmd is not None and cmd.wob_kg is not None else 0.0,
        hoist_cmd_m_s=core.velocity_out_m_s,
        rpm_setpoint=core.rpm_target,
        rpm_cmd=core.rpm_out,
        tare_kg=core.tare_kg,
        speed=core.speed,
        autodriller=asdict(core.autodriller.components),
        # docs/gateway.md "Lock-step", docs/drives.md "state/gateway drives"
        extra={"lockstep": gw.lockstep.snapshot(), "drives": gw.drives.snapshot()},
    ).to_map()
