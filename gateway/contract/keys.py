"""The Zenoh key scheme of a rig: the only module that builds or parses key expressions.

Key space (``<rig_id>`` from config, default ``sim0``)::

    rig/<rig_id>/cmd/hoist          controller -> gateway   hoist command
    rig/<rig_id>/cmd/topdrive       controller -> gateway   top-drive command
    rig/<rig_id>/cmd/estop          controller, operator -> gateway  e-stop (latched)
    rig/<rig_id>/cmd/reset          controller, operator -> gateway   clear e-stop / faults
    rig/<rig_id>/cmd/program        operator -> controller  start / stop the drilling program
    rig/<rig_id>/meas               gateway, one map per rig cycle
    rig/<rig_id>/state/gateway      gateway health, >= 2 Hz
    rig/<rig_id>/state/controller   controller state
    rig/<rig_id>/alive/gateway      liveliness token
    rig/<rig_id>/alive/controller   liveliness token
    rig/<rig_id>/config/gateway     queryable: limits, rig id, DBC hash, versions
    rig/<rig_id>/tare               queryable: re-zero the load cell (off bottom only)
    rig/<rig_id>/lockstep/controller  controller -> gateway  lock-step: done answering meas t
                                    (only while meas.lockstep is true; docs/gateway.md "Lock-step")
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import zenoh

from gateway.contract.errors import ConfigError

#: First chunk of every rigbus key.
ROOT = "rig"
#: Version of the key space and payload contract, published in ``config/gateway``.
CONTRACT_VERSION = "v0"
DEFAULT_RIG_ID = "sim0"
_RIG_ID_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


@dataclass(frozen=True)
class KeySpec:
    """One key of the rig's key space, as documented (``docs/contract.md`` is generated from these)."""

    suffix: str  # after rig/<rig_id>/
    kind: str  # "put" (publish/subscribe), "queryable", "liveliness"
    writer: str  # who publishes / serves / holds it (the secure router's ACL enforces this)
    reader: str
    payload: str  # the typed class, or what the payload is
    rate: str


#: The whole key space of one rig: the single source of the documented key table.
KEY_SPECS: tuple[KeySpec, ...] = (
    KeySpec("cmd/hoist", "put", "controller", "gateway", "`HoistCommand` {mode, wob_kg | velocity_m_s, seq, t}",
            ">= 2 Hz rig time while driving (watchdog 0.5 s); 10 Hz recommended"),
    KeySpec("cmd/topdrive", "put", "controller", "gateway", "`TopdriveCommand` {rpm, seq, t}",
            "on change or with the hoist stream"),
    KeySpec("cmd/estop", "put", "controller, operator", "gateway", "`EstopCommand` {active, seq, t}; latches",
            "on event"),
    KeySpec("cmd/reset", "put", "controller, operator", "gateway", "`ResetCommand` {seq, t}", "on event"),
    KeySpec("cmd/program", "put", "operator", "controller", "`ProgramCommand` {action: start | stop, seq, t}",
            "on event"),
    KeySpec("meas", "put", "gateway", "everyone", "`Measurement`", "one per rig cycle (50 Hz rig time)"),
    KeySpec("state/gateway", "put", "gateway", "everyone", "`GatewayStatus`",
            "5 Hz wall (>= 2 Hz) and on every state change"),
    KeySpec("state/controller", "put", "controller", "everyone", "`ControllerStatus`", "on every program step"),
    KeySpec("alive/gateway", "liveliness", "gateway", "everyone", "liveliness token", "while the gateway runs"),
    KeySpec("alive/controller", "liveliness", "controller", "everyone", "liveliness token",
            "while the controller runs"),
    KeySpec("config/gateway", "queryable", "gateway", "everyone", "`GatewayConfigReport`", "on query"),
    KeySpec("tare", "queryable", "gateway", "controller",
            "`TareReply`: {ok: true, tare_kg, previous_tare_kg, t} or {ok: false, reason, error, tare_kg}, others nil",
            "on query; off bottom, hoist still only"),
    KeySpec("lockstep/controller", "put", "controller", "gateway",
            "`StepReply` {t, seq, cmd_seq}: done answering the meas of rig time t",
            "only while meas.lockstep (simulated rigs)"),
)


def validate_rig_id(rig_id: str) -> str:
    """Return ``rig_id`` if it is a single safe key chunk, else raise :class:`ConfigError`."""
    if not isinstance(rig_id, str) or not _RIG_ID_RE.match(rig_id):
        raise ConfigError(f"rig id {rig_id!r} must be 1-64 characters of [A-Za-z0-9_-]")
    return rig_id


@dataclass(frozen=True)
class RigKeys:
    """All key expressions of one rig."""

    rig_id: str = DEFAULT_RIG_ID

    def __post_init__(self) -> None:
        validate_rig_id(self.rig_id)

    def _key(self, suffix: str) -> str:
        return str(zenoh.KeyExpr(f"{ROOT}/{self.rig_id}").join(suffix))

    @property
    def root(self) -> str:
        return f"{ROOT}/{self.rig_id}"

    @property
    def everything(self) -> str:
        """``rig/<id>/**``: all of the rig's keys (for recorders and monitors)."""
        return self._key("**")

    @property
    def cmd_all(self) -> str:
        return self._key("cmd/**")

    @property
    def cmd_hoist(self) -> str:
        return self._key("cmd/hoist")

    @property
    def cmd_topdrive(self) -> str:
        return self._key("cmd/topdrive")

    @property
    def cmd_estop(self) -> str:
        return self._key("cmd/estop")

    @property
    def cmd_reset(self) -> str:
        return self._key("cmd/reset")

    @property
    def cmd_program(self) -> str:
        """``cmd/program``: the operator's start/stop of the drilling program (read by the controller)."""
        return self._key("cmd/program")

    @property
    def meas(self) -> str:
        return self._key("meas")

    @property
    def state_gateway(self) -> str:
        return self._key("state/gateway")

    @property
    def state_controller(self) -> str:
        return self._key("state/controller")

    @property
    def alive_gateway(self) -> str:
        return self._key("alive/gateway")

    @property
    def alive_controller(self) -> str:
        return self._key("alive/controller")

    @property
    def alive_all(self) -> str:
        return self._key("alive/**")

    @property
    def config_gateway(self) -> str:
        return self._key("config/gateway")

    @property
    def tare(self) -> str:
        return self._key("tare")

    @property
    def lockstep_controller(self) -> str:
        return self._key("lockstep/controller")

    def suffix(self, key: str) -> str | None:
        """The part of ``key`` after ``rig/<id>/``, or None if the key is not this rig's."""
        prefix = self.root + "/"
        key = str(key)
        return key[len(prefix):] if key.startswith(prefix) else None


def parse_key(key: str) -> tuple[str, str]:
    """Split ``rig/<id>/<suffix>`` into ``(rig_id, suffix)``; raise :class:`ConfigError` otherwise."""
    parts = str(key).split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        raise ConfigError(f"key {key!r} is not in the rigbus key space {ROOT}/<rig_id>/...")
    return validate_rig_id(parts[1]), parts[2]
