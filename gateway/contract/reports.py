"""Typed status payloads: ``state/gateway``, ``state/controller``, ``config/gateway`` and the ``tare`` reply.

Each class is the wire map field for field (``docs/gateway.md`` and ``docs/bench.md`` document
them); :meth:`to_payload` packs it, :meth:`from_payload` parses an untrusted one strictly
(:class:`~gateway.contract.errors.PayloadError`), keeping unknown keys in ``extra`` so a reader
of contract v0 accepts a newer publisher. :func:`gateway.contract.typed.json_schema` gives each
one's JSON Schema.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gateway.contract.payloads import pack, telemetry
from gateway.contract.typed import from_map, to_map


class _Payload:
    """msgpack (de)serialisation shared by the status classes."""

    def to_map(self) -> dict[str, Any]:
        return to_map(self)

    def to_payload(self) -> bytes:
        return pack(to_map(self))

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> Any:
        return from_map(cls, telemetry(data))


@dataclass(slots=True)
class WatchdogStatus(_Payload):
    """The command watchdog: age of the last accepted hoist command, rig s (None: none yet)."""

    hoist_cmd_age_s: float | None
    timeout_s: float
    tripped: bool


@dataclass(slots=True)
class CanStatus(_Payload):
    """The CAN link as the gateway sees it."""

    link_up: bool
    channel: str
    clock_source: str
    backoff_s: float
    reconnects: int
    open_failures: int
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(slots=True)
class GatewayStatus(_Payload):
    """``state/gateway``: the safety state with its reasons, link, frame ages and counters.

    Published on every state change and at least every ``state_period_s`` (wall time).
    """

    t: float  # rig time of the report, s
    seq: int
    wall_t: float  # publisher's wall clock (UNIX s), for humans and latency estimates only
    state: str  # GatewayState
    phase: str  # SafeStopPhase
    reasons: list[str]
    watchdog: WatchdogStatus
    can: CanStatus
    can_outages: list[dict[str, Any]]
    frame_ages_s: dict[str, float | None]  # rig s since the last valid frame of each kind
    counters: dict[str, Any]  # event counts; maps of counts per kind (commands_rejected, bad_frames)
    hoist_mode: str  # active hoist mode ("" when not ACTIVE)
    wob_setpoint_kg: float
    hoist_cmd_m_s: float  # velocity sent to the hoist, m/s, positive down
    rpm_setpoint: float
    rpm_cmd: float
    tare_kg: float
    speed: float  # declared rig speed (rig s per wall s)
    autodriller: dict[str, float | bool]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(slots=True)
class ControllerStatus(_Payload):
    """``state/controller``: the drilling program's phase and the seeker's view (None = undefined)."""

    t: float
    seq: int
    phase: str
    reason: str
    wob0_kg: float | None
    rpm0: float | None
    wob_sp_kg: float | None
    rpm_sp: float | None
    wob_kg: float | None
    rpm: float | None
    torque_nm: float | None
    rop_m_h: float | None
    mse_mpa: float | None
    objective: float | None
    grad_wob: float | None
    grad_rpm: float | None
    grad_torque_wob: float | None
    torque_avg_nm: float | None
    penalty_kg: float | None
    adapting: bool
    predictive_active: bool
    reactive_active: bool
    apriori_active: bool
    rop_limit_active: bool
    depth_m: float | None
    max_depth_m: float | None
    tag_pos_m: float | None
    halts: int
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(slots=True)
class GatewayConfigReport(_Payload):
    """``config/gateway``: versions, the DBC's hash and the gateway's whole configuration.

    The configuration sections (``timeouts``, ``limits``, ``loadcell``, ...) are in ``extra``,
    one map each, exactly as in the gateway's TOML file.
    """

    rig_id: str
    contract_version: str
    gateway_version: str
    zenoh_version: str
    python_can_version: str
    dbc_sha256: str
    dbc_file: str
    bus: str
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(slots=True)
class TareReply(_Payload):
    """The ``tare`` queryable's reply.

    Accepted: ``ok`` true, the new ``tare_kg``, the ``previous_tare_kg`` and the rig time ``t`` it
    was taken at. Refused: ``ok`` false, ``reason`` (a ``TareRefusal`` name, counted in
    ``state/gateway`` ``counters.tare_refused``), ``error`` (``"<reason>: <why>"``) and the
    unchanged ``tare_kg``. Fields that do not apply are nil.
    """

    ok: bool
    tare_kg: float
    previous_tare_kg: float | None = None
    t: float | None = None
    reason: str | None = None
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
