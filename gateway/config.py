"""Rig configuration of the gateway: limits, autodriller gains, timeouts, safe stop (TOML).

Every value is a plain ``@dataclass`` field with its unit in the name. :func:`load_config`
reads a TOML file whose tables mirror the dataclasses (``[limits]``, ``[autodriller]``,
``[timeouts]``, ``[safe_stop]``, ``[link]``, ``[publish]``, ``[lockstep]``, ``[drives]``); unknown
tables or keys, wrong types and impossible values raise :class:`~gateway.contract.errors.ConfigError`
so a typo never silently falls back to a default. ``deploy/rig/gateway.toml`` documents every key.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from gateway.contract.errors import ConfigError
from gateway.contract.keys import DEFAULT_RIG_ID, validate_rig_id
from gateway.contract.tomlconfig import NumberRule, TomlSchema, read_toml
from gateway.drives.config import DrivesConfig, drives_from_dict
from gateway.lockstep import LockstepConfig


@dataclass(frozen=True)
class Limits:
    """Hard limits every setpoint is clamped to."""

    max_wob_kg: float = 45.0  # the top drive stalls near 50 kg WOB (7.2 N.m)
    max_rpm: float = 250.0
    max_hoist_speed_m_s: float = 0.02  # |velocity| in any mode, up or down
    travel_min_m: float = 0.0  # upper end of travel (position grows downward)
    travel_max_m: float = 1.45  # lower end of travel (the simulated rig stops at 1.5 m)
    max_torque_nm: float = 6.5  # filtered torque above this backs the autodriller off
    rpm_ramp_rpm_s: float = 100.0  # top-drive ramp-rate limit in normal operation


@dataclass(frozen=True)
class AutodrillerConfig:
    """PI(D) autodriller on filtered WOB -> hoist velocity (thesis Eq. 2.1)."""

    kp_m_s_per_kg: float = 1.0e-4
    ki_m_s2_per_kg: float = 5.0e-5
    kd_m_per_kg: float = 0.0  # usually 0: the derivative amplifies WOB noise
    max_down_m_s: float = 0.002  # autodriller output limit, lowering (positive)
    max_up_m_s: float = 0.002  # autodriller output limit, lifting (magnitude)
    torque_backoff_kg_per_nm: float = 10.0  # WOB setpoint reduction per N.m over the limit (P)
    torque_backoff_ki_kg_per_nm_s: float = 5.0  # ... plus an integral growing this fast per N.m over (I)
    torque_release_kg_s: float = 1.0  # the integral's release rate once below the limit


@dataclass(frozen=True)
class Timeouts:
    """Staleness rules, all in rig seconds."""

    watchdog_s: float = 0.5  # no accepted hoist command for this long -> safe stop (hoist stopped by then)
    watchdog_margin_s: float = 0.04  # trip this much early: one cycle to send + one drive step to stop
    status_timeout_s: float = 0.1  # a drive status frame older than this -> safe stop
    command_ttl_s: float = 0.25  # a command whose t is older than this is stale
    future_tolerance_s: float = 0.1  # a command whose t is this far ahead of rig time is rejected


@dataclass(frozen=True)
class SafeStopConfig:
    """The safe-stop sequence: halt, lift off bottom slowly, then spin the top drive down."""

    halt_s: float = 0.1  # hold velocity 0 this long before lifting
    liftoff_speed_m_s: float = 0.001  # lifting speed (1 mm/s)
    wob_threshold_kg: float = 2.0  # lift until the filtered WOB is below this ...
    clearance_m: float = 0.003  # ... and then this much further
    max_liftoff_s: float = 60.0  # give up lifting after this long (then spin down anyway)
    rpm_ramp_down_rpm_s: float = 100.0  # top-drive ramp down during a safe stop
    stopped_rpm: float = 1.0  # |rpm| below this counts as stopped


@dataclass(frozen=True)
class LinkConfig:
    """CAN link supervision and reconnect backoff (wall seconds: the rig clock is on the bus)."""

    recv_timeout_s: float = 0.05  # python-can recv timeout of the reader thread
    clock_timeout_s: float = 0.25  # no rig-clock frame for this long (wall) while frames arrive -> fallback clock
    reconnect_initial_s: float = 0.1
    reconnect_max_s: float = 2.0
    fallback_cycle_hz: float = 50.0  # control rate on rigs without a RIG_CLOCK frame


@dataclass(frozen=True)
class RigClockConfig:
    """Trust in RIG_CLOCK, judged against the gateway's own monotonic clock (``gateway/clockguard.py``)."""

    min_speed: float = 0.1  # a declared speed below this (0 included) -> rig_clock:speed
    max_speed: float = 100.0  # ... above this -> rig_clock:speed; also the most own-time timeouts are shortened by
    frozen_after_s: float = 0.1  # wall: frames keep coming, their time stood still this long -> rig_clock:frozen
    silent_after_s: float = 0.5  # wall: no RIG_CLOCK this long after one was seen -> rig_clock:silent
    jump_tolerance_s: float = 0.5  # rig s: ahead of declared speed x wall time by more than this -> rig_clock:jump
    recover_s: float = 0.5  # wall: a rig_clock fault stays raised this long after its cause is gone
    min_own_timeout_s: float = 0.2  # wall: an own-time timeout never trips sooner (scheduling jitter is no rig fault)


@dataclass(frozen=True)
class LoadcellConfig:
    """Hook load -> WOB: WOB = hook load - tare."""

    tare_kg: float = 30.0  # initial tare: guide frame + top drive (30 kg on the simulated rig); see tare
    on_bottom_kg: float = 2.0  # filtered WOB above this means the bit is on bottom
    max_tare_drift_kg: float = 3.0  # a tare never moves the zero further than this from tare_kg (gateway/tare.py)
    wob_filter_tau_s: float = 0.5  # low pass for wob_filt_kg (meas, safe stop, autodriller)
    torque_filter_tau_s: float = 0.5  # low pass on torque (torque limit)


@dataclass(frozen=True)
class PumpConfig:
    """Mud pump (PUMP_CMD): circulating while the rig drills or stops safely."""

    flow_lpm: float = 10.0  # flow while ACTIVE or in SAFE_STOP (Article 2: 10 l/min); 0 = pump never runs


@dataclass(frozen=True)
class PublishConfig:
    """Zenoh publication rates."""

    state_hz: float = 5.0  # state/gateway rate (wall), >= 2 Hz by contract
    #: ``meas`` kept by the gateway's publisher cache, in rig seconds (at the DBC's RIG_CLOCK rate, 50 Hz; 0: none).
    #: A recorder cut off by a network partition asks for the samples it missed when the link
    #: heals (Zenoh advanced publisher/subscriber); a cut longer than this loses the oldest ones.
    meas_history_s: float = 60.0
    #: Period of the publisher's heartbeat that lets subscribers detect missed samples, wall s.
    miss_heartbeat_s: float = 0.5


@dataclass(frozen=True)
class GatewayConfig:
    """Everything the gateway needs to know about its rig."""

    rig_id: str = DEFAULT_RIG_ID
    limits: Limits = field(default_factory=Limits)
    autodriller: AutodrillerConfig = field(default_factory=AutodrillerConfig)
    timeouts: Timeouts = field(default_factory=Timeouts)
    safe_stop: SafeStopConfig = field(default_factory=SafeStopConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    rig_clock: RigClockConfig = field(default_factory=RigClockConfig)
    loadcell: LoadcellConfig = field(default_factory=LoadcellConfig)
    pump: PumpConfig = field(default_factory=PumpConfig)
    publish: PublishConfig = field(default_factory=PublishConfig)
    lockstep: LockstepConfig = field(default_factory=LockstepConfig)  # only if the rig asks (RIG_CLOCK)
    drives: DrivesConfig = field(default_factory=DrivesConfig)  # [drives]: see gateway.drives.config

    def __post_init__(self) -> None:
        validate_rig_id(self.rig_id)
        lim = self.limits
        if not lim.travel_min_m < lim.travel_max_m:
            raise ConfigError(f"limits.travel_min_m ({lim.travel_min_m}) must be < travel_max_m ({lim.travel_max_m})")
        if self.publish.state_hz < 2.0:
            raise ConfigError(f"publish.state_hz must be >= 2 (contract), got {self.publish.state_hz}")
        if self.timeouts.watchdog_margin_s >= self.timeouts.watchdog_s:
            raise ConfigError("timeouts.watchdog_margin_s must be smaller than timeouts.watchdog_s")
        if self.timeouts.command_ttl_s > self.timeouts.watchdog_s:
            raise ConfigError("timeouts.command_ttl_s must not exceed timeouts.watchdog_s")
        if not self.rig_clock.min_speed <= 1.0 <= self.rig_clock.max_speed:
            raise ConfigError("rig_clock.min_speed must be <= 1 <= rig_clock.max_speed (a real rig declares speed 1)")

    def with_rig_id(self, rig_id: str) -> GatewayConfig:
        return replace(self, rig_id=rig_id)

    def as_dict(self) -> dict[str, Any]:
        """Nested plain dict (for ``config/gateway``)."""
        out: dict[str, Any] = {"rig_id": self.rig_id}
        for section in _SECTIONS:
            obj = getattr(self, section)
            out[section] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        out["drives"] = self.drives.as_dict()
        return out


_SECTIONS: dict[str, type] = {
    "limits": Limits,
    "autodriller": AutodrillerConfig,
    "timeouts": Timeouts,
    "safe_stop": SafeStopConfig,
    "link": LinkConfig,
    "rig_clock": RigClockConfig,
    "loadcell": LoadcellConfig,
    "pump": PumpConfig,
    "publish": PublishConfig,
    "lockstep": LockstepConfig,
}
#: Fields that may be zero, or of any sign (all other numbers must be finite and > 0).
_NUMBERS = NumberRule.of(zero_ok={"kd_m_per_kg", "ki_m_s2_per_kg", "flow_lpm", "meas_history_s"},
                         signed_ok={"travel_min_m", "tare_kg"})
#: The gateway TOML: one table per dataclass (the shared strict loader of the contract).
SCHEMA = TomlSchema("gateway config", _SECTIONS, numbers=_NUMBERS)


def config_from_dict(data: dict[str, Any]) -> GatewayConfig:
    """Build a :class:`GatewayConfig` from a parsed TOML document (strict)."""
    kwargs = SCHEMA.from_dict({k: v for k, v in data.items() if k != "drives"})
    if "drives" in data:  # nested tables: gateway.drives.config reads them with the same strict loader
        kwargs["drives"] = drives_from_dict(data["drives"])
    return GatewayConfig(**kwargs)


def load_config(path: str | Path) -> GatewayConfig:
    """Read and validate a gateway TOML config file."""
    return config_from_dict(read_toml(path, SCHEMA.what))
