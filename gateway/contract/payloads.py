"""The msgpack payload contract: the only module that knows the wire layout of Zenoh values.

Every payload is one msgpack map with string keys, sent with ``encoding="application/msgpack"``.
``t`` is rig time in seconds, ``seq`` an integer increasing per publisher; other field names
carry their unit (``wob_kg``, ``velocity_m_s``). Sign conventions follow ``rig.dbc``: positive
hoist velocity is downward.

Payloads from the network are untrusted. :func:`unpack` bounds size and container lengths,
accepts only a flat map of scalars and rejects NaN/inf; the ``*Command.from_payload`` parsers
check every field's presence and type. Both raise :class:`~gateway.contract.errors.PayloadError`.
Clamping to the rig's limits and staleness/order checks are the gateway's job, not this module's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import msgpack

from gateway.contract.errors import PayloadError

ENCODING = "application/msgpack"
#: Largest command payload accepted, bytes. Real commands are < 100 bytes.
MAX_COMMAND_BYTES = 1024
#: Largest telemetry payload accepted by readers, bytes.
MAX_TELEMETRY_BYTES = 65536


def pack(obj: Mapping[str, Any]) -> bytes:
    """Serialise a map to msgpack bytes."""
    return msgpack.packb(obj, use_bin_type=True)


def unpack(
    data: bytes | bytearray | memoryview, max_bytes: int = MAX_COMMAND_BYTES, flat: bool = True
) -> dict[str, Any]:
    """Parse untrusted msgpack into a dict with string keys.

    ``flat=True`` (commands) accepts only scalar values; telemetry may nest one level of
    maps/lists. Floats must be finite. Raises :class:`PayloadError` on anything else.
    """
    raw = bytes(data)
    if len(raw) > max_bytes:
        raise PayloadError(f"payload of {len(raw)} bytes exceeds the limit of {max_bytes} bytes")
    try:
        obj = msgpack.unpackb(
            raw,
            raw=False,
            strict_map_key=True,
            max_str_len=min(max_bytes, 4096),
            max_bin_len=min(max_bytes, 4096),
            max_array_len=256,
            max_map_len=256,
            max_ext_len=0,
            use_list=True,
        )
    # ExtraData, FormatError, StackError and UnicodeDecodeError are all ValueErrors; unhashable
    # map keys raise TypeError.
    except (ValueError, TypeError, RecursionError) as e:
        raise PayloadError(f"payload is not valid msgpack: {type(e).__name__}: {e}") from e
    if not isinstance(obj, dict):
        raise PayloadError(f"payload must be a msgpack map, got {type(obj).__name__}")
    _check_values(obj, depth=0 if flat else 2)
    return obj


def _check_values(obj: Mapping[str, Any], depth: int) -> None:
    for key, value in obj.items():
        if not isinstance(key, str):
            raise PayloadError(f"payload keys must be strings, got {type(key).__name__}")
        _check_value(key, value, depth)


def _check_value(key: str, value: Any, depth: int) -> None:
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise PayloadError(f'field "{key}" must be finite, got {value}')
        return
    if isinstance(value, dict) and depth > 0:
        _check_values(value, depth - 1)
        return
    if isinstance(value, list) and depth > 0:
        for item in value:
            _check_value(key, item, depth - 1)
        return
    raise PayloadError(f'field "{key}" has unsupported type {type(value).__name__}')


# --- field accessors -----------------------------------------------------------------------
def _require(obj: Mapping[str, Any], key: str) -> Any:
    if key not in obj:
        raise PayloadError(f'required field "{key}" is missing')
    return obj[key]


def get_number(obj: Mapping[str, Any], key: str) -> float:
    """Finite real number field (bools are not numbers here)."""
    value = _require(obj, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PayloadError(f'field "{key}" must be a number, got {type(value).__name__}')
    value = float(value)
    if not math.isfinite(value):
        raise PayloadError(f'field "{key}" must be finite, got {value}')
    return value


def get_seq(obj: Mapping[str, Any]) -> int:
    """Non-negative integer ``seq`` that fits in 63 bits."""
    value = _require(obj, "seq")
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**63:
        raise PayloadError(f'field "seq" must be an integer in [0, 2**63), got {value!r}')
    return value


def get_bool(obj: Mapping[str, Any], key: str) -> bool:
    value = _require(obj, key)
    if not isinstance(value, bool):
        raise PayloadError(f'field "{key}" must be a boolean, got {type(value).__name__}')
    return value


# --- commands ------------------------------------------------------------------------------
class HoistMode(StrEnum):
    """Hoist command modes."""

    WOB = "wob"  # gateway autodriller holds wob_kg
    VELOCITY = "velocity"  # direct velocity_m_s, positive = down
    HOLD = "hold"  # velocity 0


@dataclass(frozen=True, slots=True)
class HoistCommand:
    """``cmd/hoist``: {mode, wob_kg | velocity_m_s, seq, t}."""

    mode: HoistMode
    seq: int
    t: float
    wob_kg: float | None = None
    velocity_m_s: float | None = None

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> HoistCommand:
        obj = unpack(data)
        mode_text = _require(obj, "mode")
        try:
            mode = HoistMode(mode_text)
        except ValueError:
            raise PayloadError(f'field "mode" must be one of wob, velocity, hold, got {mode_text!r}') from None
        seq, t = get_seq(obj), get_number(obj, "t")
        if mode is HoistMode.WOB:
            return cls(mode, seq, t, wob_kg=get_number(obj, "wob_kg"))
        if mode is HoistMode.VELOCITY:
            return cls(mode, seq, t, velocity_m_s=get_number(obj, "velocity_m_s"))
        return cls(mode, seq, t)

    def to_payload(self) -> bytes:
        obj: dict[str, Any] = {"mode": self.mode.value, "seq": self.seq, "t": self.t}
        if self.wob_kg is not None:
            obj["wob_kg"] = self.wob_kg
        if self.velocity_m_s is not None:
            obj["velocity_m_s"] = self.velocity_m_s
        return pack(obj)


@dataclass(frozen=True, slots=True)
class TopdriveCommand:
    """``cmd/topdrive``: {rpm, seq, t}."""

    rpm: float
    seq: int
    t: float

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> TopdriveCommand:
        obj = unpack(data)
        return cls(get_number(obj, "rpm"), get_seq(obj), get_number(obj, "t"))

    def to_payload(self) -> bytes:
        return pack({"rpm": self.rpm, "seq": self.seq, "t": self.t})


@dataclass(frozen=True, slots=True)
class EstopCommand:
    """``cmd/estop``: {active, seq, t}. ``active=True`` latches the e-stop."""

    active: bool
    seq: int
    t: float

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> EstopCommand:
        obj = unpack(data)
        return cls(get_bool(obj, "active"), get_seq(obj), get_number(obj, "t"))

    def to_payload(self) -> bytes:
        return pack({"active": self.active, "seq": self.seq, "t": self.t})


@dataclass(frozen=True, slots=True)
class ResetCommand:
    """``cmd/reset``: {seq, t}. Clears a released e-stop and latched faults."""

    seq: int
    t: float

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> ResetCommand:
        obj = unpack(data)
        return cls(get_seq(obj), get_number(obj, "t"))

    def to_payload(self) -> bytes:
        return pack({"seq": self.seq, "t": self.t})


class ProgramAction(StrEnum):
    """What an operator asks of the drilling program on ``cmd/program``."""

    START = "start"  # leave WAIT_START: tare, tag bottom and drill
    STOP = "stop"  # finish safely: pull off bottom, stop rotation, DONE


@dataclass(frozen=True, slots=True)
class ProgramCommand:
    """``cmd/program``: {action: "start" | "stop", seq, t} (operator -> controller).

    ``t`` is rig time (e.g. the newest ``meas.t``); the controller rejects stale, future and
    out-of-order commands like the gateway does (``controller/operator.py``).
    """

    action: ProgramAction
    seq: int
    t: float

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> ProgramCommand:
        obj = unpack(data)
        text = _require(obj, "action")
        try:
            action = ProgramAction(text)
        except ValueError:
            raise PayloadError(f'field "action" must be one of start, stop, got {text!r}') from None
        return cls(action, get_seq(obj), get_number(obj, "t"))

    def to_payload(self) -> bytes:
        return pack({"action": self.action.value, "seq": self.seq, "t": self.t})


@dataclass(frozen=True, slots=True)
class StepReply:
    """``lockstep/controller``: {t, seq, cmd_seq}, lock-step only (``meas.lockstep`` true).

    The controller has published everything it sends in reply to the ``meas`` stamped ``t``
    (its rig time, as every command it sent for it carries in ``t``); ``cmd_seq`` is the ``seq``
    of the last ``cmd/hoist`` + ``cmd/topdrive`` it sent for it (0: none). ``seq`` +1 per reply.
    """

    t: float
    seq: int
    cmd_seq: int = 0

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> StepReply:
        obj = unpack(data)
        cmd_seq = obj.get("cmd_seq", 0)
        if isinstance(cmd_seq, bool) or not isinstance(cmd_seq, int) or not 0 <= cmd_seq < 2**63:
            raise PayloadError(f'field "cmd_seq" must be an integer in [0, 2**63), got {cmd_seq!r}')
        return cls(get_number(obj, "t"), get_seq(obj), cmd_seq)

    def to_payload(self) -> bytes:
        return pack({"t": self.t, "seq": self.seq, "cmd_seq": self.cmd_seq})


# --- telemetry -----------------------------------------------------------------------------
@dataclass(slots=True)
class Measurement:
    """``meas``: one map per rig cycle, published by the gateway.

    ``wob_kg`` = hook load - tare (raw, noisy); ``wob_filt_kg`` the autodriller's filtered WOB.
    ``block_pos_m`` increases downward from the upper travel limit; ``hoist_vel_m_s`` > 0 is down.
    """

    t: float
    seq: int
    wob_kg: float
    hookload_kg: float
    block_pos_m: float
    hoist_vel_m_s: float
    rpm: float
    torque_nm: float
    flow_lpm: float
    on_bottom: bool
    wob_filt_kg: float = 0.0
    tare_kg: float = 0.0
    state: str = ""
    estop: bool = False
    upper_limit: bool = False
    lower_limit: bool = False
    target_depth: bool = False
    stall: bool = False
    hoist_fault: int = 0
    topdrive_fault: int = 0
    speed: float = 1.0
    #: The rig runs lock-step (RIG_CLOCK ``lockstep``): a controller answers every meas on
    #: ``lockstep/controller``; false on a real rig.
    lockstep: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def to_payload(self) -> bytes:
        # Field by field, not dataclasses.asdict (its deep copy cost ~100 us per meas, every cycle).
        obj = {name: getattr(self, name) for name in _MEAS_FIELDS}
        obj.update(self.extra)
        return pack(obj)

    @classmethod
    def from_payload(cls, data: bytes | bytearray | memoryview) -> Measurement:
        obj = unpack(data, max_bytes=MAX_TELEMETRY_BYTES, flat=False)
        try:
            meas = cls(
                t=get_number(obj, "t"),
                seq=get_seq(obj),
                wob_kg=get_number(obj, "wob_kg"),
                hookload_kg=get_number(obj, "hookload_kg"),
                block_pos_m=get_number(obj, "block_pos_m"),
                hoist_vel_m_s=get_number(obj, "hoist_vel_m_s"),
                rpm=get_number(obj, "rpm"),
                torque_nm=get_number(obj, "torque_nm"),
                flow_lpm=get_number(obj, "flow_lpm"),
                on_bottom=get_bool(obj, "on_bottom"),
            )
        except PayloadError:
            raise
        known = set(cls.__dataclass_fields__) - {"extra"}
        for key in known - {"t", "seq", "wob_kg", "hookload_kg", "block_pos_m", "hoist_vel_m_s", "rpm",
                            "torque_nm", "flow_lpm", "on_bottom"}:
            if key in obj:
                setattr(meas, key, obj[key])
        meas.extra = {k: v for k, v in obj.items() if k not in known}
        return meas


#: ``meas`` fields in wire order (everything but ``extra``, whose keys are merged in after them).
_MEAS_FIELDS = tuple(f for f in Measurement.__dataclass_fields__ if f != "extra")


def telemetry(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Parse any rigbus telemetry payload (``state/*``, ``meas``, ``config/*``) into a dict."""
    return unpack(data, max_bytes=MAX_TELEMETRY_BYTES, flat=False)
