"""Drive-profile configuration: the ``[drives]`` table (profile, CiA 402 node ids, timing, units).

``[drives] profile = "rigbus" | "cia402"``; the CiA 402 profile reads ``[drives.cia402]``
(boot, heartbeat, PDO timing) and ``[drives.hoist]`` / ``[drives.topdrive]`` (node id and the
drive-unit conversion). The defaults match the simrig's emulated drives (``simrig/eds/*.eds``).
Strict like :mod:`gateway.config`: unknown keys, wrong types and impossible values raise
:class:`~gateway.contract.errors.ConfigError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from gateway.contract.errors import ConfigError
from gateway.contract.tomlconfig import NumberRule, TomlSchema

#: Drive profile names (``[drives] profile``, ``gateway run --drives``).
PROFILE_NAMES = ("rigbus", "cia402")


@dataclass(frozen=True)
class HoistDriveConfig:
    """The hoist's CiA 402 node: block m/s <-> motor through the ball-screw lead and the gear."""

    node_id: int = 2
    lead_m: float = 0.005  # block travel per ball-screw revolution
    gear_ratio: float = 10.0  # motor revolutions per ball-screw revolution
    position_units_per_rev: float = 4096.0  # 0x6064 increments per motor revolution
    velocity_units_per_rpm: float = 10.0  # 0x606C / 0x60FF units per motor rpm (10: 0.1 rpm units)
    polarity: float = 1.0  # +1: positive drive velocity moves the block down (rig.dbc: positive = down)
    position_offset_m: float = 0.0  # block position when 0x6064 reads 0 (0 m = upper travel limit)
    rated_torque_nm: float = 2.0  # 0x6076 of the drive (checked at boot), motor N.m

    def m_s_to_units(self, m_s: float) -> int:
        """Block velocity (m/s, + down) -> 0x60FF target velocity (drive units)."""
        rpm = m_s / self.lead_m * self.gear_ratio * 60.0 * self.polarity
        return round(rpm * self.velocity_units_per_rpm)

    def units_to_m_s(self, units: int) -> float:
        rpm = units / self.velocity_units_per_rpm
        return rpm / 60.0 / self.gear_ratio * self.lead_m * self.polarity

    def units_to_m(self, units: int) -> float:
        """0x6064 position actual (increments) -> block position, m (0 at the upper limit)."""
        revs = units / self.position_units_per_rev / self.gear_ratio
        return self.position_offset_m + revs * self.lead_m * self.polarity

    def permille_to_nm(self, permille: int) -> float:
        """0x6077 torque actual (per mille of rated torque) -> motor torque, N.m."""
        return permille / 1000.0 * self.rated_torque_nm


@dataclass(frozen=True)
class TopdriveDriveConfig:
    """The top drive's CiA 402 node: string rpm <-> motor through the gear; torque at the string."""

    node_id: int = 3
    gear_ratio: float = 1.0  # motor revolutions per string revolution
    velocity_units_per_rpm: float = 10.0  # 0x606C / 0x60FF units per motor rpm
    polarity: float = 1.0
    rated_torque_nm: float = 10.0  # 0x6076 of the drive (checked at boot), motor N.m

    def rpm_to_units(self, rpm: float) -> int:
        return round(rpm * self.gear_ratio * self.polarity * self.velocity_units_per_rpm)

    def units_to_rpm(self, units: int) -> float:
        return units / self.velocity_units_per_rpm / self.gear_ratio * self.polarity

    def permille_to_nm(self, permille: int) -> float:
        """0x6077 torque actual -> torque at the string, N.m (motor torque times the gear)."""
        return permille / 1000.0 * self.rated_torque_nm * self.gear_ratio * self.polarity


@dataclass(frozen=True)
class Cia402Config:
    """Boot, heartbeat and PDO timing of the CiA 402 profile (wall seconds / ms, as CANopen)."""

    gateway_node_id: int = 1  # our heartbeat goes out on 0x700 + this
    boot_timeout_s: float = 2.0  # wait this long for a node's boot-up after NMT reset communication
    boot_retries: int = 3  # boot attempts per node before it is reported failed (then retried slowly)
    boot_retry_interval_s: float = 2.0  # pause between two boot rounds of a failed node
    sdo_timeout_s: float = 0.3  # one SDO request's response timeout (canopen RESPONSE_TIMEOUT)
    heartbeat_period_s: float = 0.05  # the gateway's producer heartbeat
    drive_heartbeat_ms: int = 50  # written to 0x1017 (the drives' producer heartbeat)
    consumer_heartbeat_ms: int = 250  # written to 0x1016:01 (the drives watch our heartbeat)
    heartbeat_timeout_s: float = 0.3  # a drive heartbeat older than this -> SAFE_STOP heartbeat:<axis>
    tpdo_event_ms: int = 20  # TPDO event timer written to 0x1800:05 / 0x1801:05 (transmission type 0xFF)
    abort_connection_option: int = 3  # 0x6007: 3 = quick stop when our heartbeat is lost
    quick_stop_option: int = 2  # 0x605A: 2 = quick-stop ramp, then switch on disabled


@dataclass(frozen=True)
class DrivesConfig:
    """``[drives]``: which profile talks to the hoist and the top drive, and its parameters."""

    profile: str = "rigbus"
    cia402: Cia402Config = field(default_factory=Cia402Config)
    hoist: HoistDriveConfig = field(default_factory=HoistDriveConfig)
    topdrive: TopdriveDriveConfig = field(default_factory=TopdriveDriveConfig)

    def __post_init__(self) -> None:
        if self.profile not in PROFILE_NAMES:
            raise ConfigError(f"drives.profile must be one of {', '.join(PROFILE_NAMES)}, got {self.profile!r}")
        ids = {self.cia402.gateway_node_id, self.hoist.node_id, self.topdrive.node_id}
        if len(ids) != 3:
            raise ConfigError("drives: gateway_node_id, hoist.node_id and topdrive.node_id must differ")
        for node_id in ids:
            if not 1 <= node_id <= 127:
                raise ConfigError(f"drives: CANopen node ids are 1..127, got {node_id}")
        if self.cia402.abort_connection_option not in (0, 1, 2, 3):
            raise ConfigError("drives.cia402.abort_connection_option must be 0, 1, 2 or 3 (0x6007)")
        for axis in (self.hoist, self.topdrive):
            if axis.polarity not in (1.0, -1.0):
                raise ConfigError(f"drives: polarity must be 1 or -1, got {axis.polarity}")

    def as_dict(self) -> dict[str, Any]:
        return {"profile": self.profile, **{name: _fields(getattr(self, name)) for name in _TABLES}}


_TABLES: dict[str, type] = {"cia402": Cia402Config, "hoist": HoistDriveConfig, "topdrive": TopdriveDriveConfig}
#: The [drives.*] tables through the contract's one strict TOML loader (ints there must be > 0).
_SCHEMA = TomlSchema("gateway config [drives]", _TABLES,
                     numbers=NumberRule.of(signed_ok={"polarity", "position_offset_m"}), top_level=("profile",))


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def drives_from_dict(data: Any) -> DrivesConfig:
    """Build :class:`DrivesConfig` from the parsed ``[drives]`` TOML table (strict)."""
    if not isinstance(data, dict):
        raise ConfigError(f"[drives] must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_TABLES) - {"profile"})
    if unknown:
        raise ConfigError(f"unknown key(s) in [drives]: {', '.join(unknown)} (known: profile, {', '.join(_TABLES)})")
    profile = data.get("profile", "rigbus")
    if not isinstance(profile, str):
        raise ConfigError(f"drives.profile must be a string, got {profile!r}")
    kwargs: dict[str, Any] = {name: _SCHEMA.section(f"drives.{name}", cls, data[name])
                              for name, cls in _TABLES.items() if name in data}
    return DrivesConfig(profile=profile, **kwargs)
