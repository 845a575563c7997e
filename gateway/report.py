"""The gateway's published reports: ``state/gateway`` and ``config/gateway``.

Built from the gateway's parts as the contract's typed classes
(:class:`~gateway.contract.reports.GatewayStatus`, :class:`~gateway.contract.reports.GatewayConfigReport`);
no I/O here. ``docs/gateway.md`` documents every field.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import can
import zenoh

from gateway import __version__
from gateway.config import GatewayConfig
from gateway.contract.codec import RigCodec
from gateway.contract.keys import CONTRACT_VERSION
from gateway.contract.reports import CanStatus, GatewayConfigReport, GatewayStatus, WatchdogStatus
from gateway.contract.states import GatewayState
from gateway.snapshot import CoreSnapshot, LinkSnapshot


def config_report(cfg: GatewayConfig, codec: RigCodec, bus_description: str) -> dict[str, Any]:
    """``config/gateway``: versions, DBC hash and the whole rig config."""
    return GatewayConfigReport(
        rig_id=cfg.rig_id,
        contract_version=CONTRACT_VERSION,
        gateway_version=__version__,
        zenoh_version=str(getattr(zenoh, "__version__", "")),
        python_can_version=str(can.__version__),
        dbc_sha256=codec.dbc_sha256,
        dbc_file=codec.dbc_path.name,
        bus=bus_description,
        extra={k: v for k, v in cfg.as_dict().items() if k != "rig_id"},
    ).to_map()


def state_report(core: CoreSnapshot, link: LinkSnapshot, watchdog_s: float, seq: int,
                 wall_t: float | None = None) -> dict[str, Any]:
    """``state/gateway``: state, reasons, watchdog, CAN link, frame ages, counters."""
    cmd = core.hoist_cmd
    return GatewayStatus(
        t=core.t_s if core.t_s is not None else 0.0,
        seq=seq,
        wall_t=time.time() if wall_t is None else wall_t,
        state=str(core.state),
        phase=str(core.phase),
        reasons=list(core.reasons),
        watchdog=WatchdogStatus(hoist_cmd_age_s=core.hoist_cmd_age_s, timeout_s=watchdog_s,
                                tripped="watchdog" in core.reasons),
        can=CanStatus(link_up=core.link_up, channel=link.channel, clock_source=link.clock_source,
                      backoff_s=link.backoff_s, reconnects=link.reconnects, open_failures=link.open_failures),
        can_outages=link.outages,
        frame_ages_s=dict(core.frame_ages_s),
        counters=dict(link.counters),
        hoist_mode=str(cmd.mode) if cmd is not None and core.state is GatewayState.ACTIVE else "",
        wob_setpoint_kg=cmd.wob_kg if cmd is not None and cmd.wob_kg is not None else 0.0,
        hoist_cmd_m_s=core.velocity_out_m_s,
        rpm_setpoint=core.rpm_target,
        rpm_cmd=core.rpm_out,
        tare_kg=core.tare_kg,
        speed=core.speed,
        autodriller=asdict(core.autodriller),
        # docs/gateway.md "Lock-step", docs/drives.md "state/gateway drives"
        extra={"lockstep": link.lockstep, "drives": link.drives},
    ).to_map()
