"""Strict CAN codec for the rig's DBC: signals <-> frames with rolling counter and CRC-8.

Only this module (through ``rig.dbc``) knows frame ids, layouts and scaling. It wraps cantools
and turns every way a frame can be wrong into one of our :mod:`gateway.contract.errors`:

* unknown arbitration id          -> :class:`~gateway.contract.errors.UnknownFrameError`
* DLC not the DBC length          -> :class:`~gateway.contract.errors.FrameLengthError`
* CRC-8 SAE J1850 mismatch        -> :class:`~gateway.contract.errors.CrcError`
* value outside the DBC range     -> :class:`~gateway.contract.errors.SignalRangeError`
* repeated / replayed counter     -> :class:`~gateway.contract.errors.CounterError` (:class:`CounterTracker`)

Frame convention (all messages): 8 bytes, byte 6 = ``counter`` (+1 mod 256 per transmission),
byte 7 = ``crc`` = CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, as
``crccheck.crc.Crc8SaeJ1850``) of bytes 0..6.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import can
import cantools
import cantools.database
from cantools.database.can import Message as DbcMessage

from gateway.contract.errors import (
    CounterError,
    CrcError,
    FrameLengthError,
    SignalRangeError,
    UnknownFrameError,
)

#: Signals every message carries that the codec fills in itself.
COUNTER_SIGNAL = "counter"
CRC_SIGNAL = "crc"
COUNTER_MODULO = 256
#: Signals added to a frame after rigbus-1.0 that an encoder may omit (they then encode as this
#: value), so a node written before them keeps sending valid frames: RIG_CLOCK ``lockstep``.
DEFAULTED_SIGNALS: dict[str, dict[str, int]] = {"RIG_CLOCK": {"lockstep": 0}}


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data`` (same result as ``crccheck.crc.Crc8SaeJ1850.calc``)."""
    crc = 0xFF
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def default_dbc_path() -> Path:
    """Path of the packaged ``gateway/contract/rig.dbc``."""
    return Path(str(resources.files("gateway.contract").joinpath("rig.dbc")))


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """A frame that passed every strict check."""

    name: str
    frame_id: int
    signals: dict[str, float]
    counter: int
    timestamp: float = 0.0


class RigCodec:
    """Strict encoder/decoder for the frames of ``rig.dbc``."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        self.dbc_path = path
        self.dbc_text = path.read_text()
        self.dbc_sha256 = hashlib.sha256(self.dbc_text.encode()).hexdigest()
        self.database = cantools.database.load_string(self.dbc_text, database_format="dbc", strict=True)
        self._by_name: dict[str, DbcMessage] = {m.name: m for m in self.database.messages}
        self._by_id: dict[int, DbcMessage] = {m.frame_id: m for m in self.database.messages}
        # Per-message (signal name, minimum, maximum, half scale step) for range checks.
        self._ranges: dict[int, list[tuple[str, float, float, float]]] = {}
        for msg in self.database.messages:
            ranges = []
            for sig in msg.signals:
                if sig.minimum is not None and sig.maximum is not None:
                    ranges.append((sig.name, float(sig.minimum), float(sig.maximum), abs(float(sig.scale)) / 2))
            self._ranges[msg.frame_id] = ranges

    # --- lookup -----------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Message names in id order."""
        return [m.name for m in sorted(self.database.messages, key=lambda m: m.frame_id)]

    def message(self, name: str) -> DbcMessage:
        """The cantools message ``name``; raises :class:`UnknownFrameError` if absent."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownFrameError(f'Message "{name}" is not defined in {self.dbc_path.name}') from None

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name``."""
        return int(self.message(name).frame_id)

    def name_of(self, frame_id: int) -> str:
        """Message name of ``frame_id``; raises :class:`UnknownFrameError` if absent."""
        try:
            return str(self._by_id[frame_id].name)
        except KeyError:
            raise UnknownFrameError(f"Frame id 0x{frame_id:03X} is not defined in {self.dbc_path.name}") from None

    def cycle_time_s(self, name: str) -> float:
        """Nominal cycle time of message ``name`` in seconds (DBC ``GenMsgCycleTime``)."""
        cycle_ms = self.message(name).cycle_time
        return (cycle_ms or 0) / 1000.0

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """DBC ``[min|max]`` of ``signal`` in message ``name``."""
        sig = self.message(name).get_signal_by_name(signal)
        return float(sig.minimum), float(sig.maximum)

    # --- encode -----------------------------------------------------------------------------
    def encode(self, name: str, signals: Mapping[str, float | int | bool], counter: int) -> bytes:
        """Encode ``signals`` (all but counter/crc) with ``counter``; append the CRC-8.

        Raises :class:`SignalRangeError` for a value outside the DBC range or a missing signal.
        """
        msg = self.message(name)
        values: dict[str, float | int] = {**DEFAULTED_SIGNALS.get(name, {})}
        values.update({k: (int(v) if isinstance(v, bool) else v) for k, v in signals.items()})
        values[COUNTER_SIGNAL] = counter % COUNTER_MODULO
        values[CRC_SIGNAL] = 0
        try:
            # Our own range check, then cantools without its (2.5x dearer) strict pass: the same
            # frames are refused (missing signal, NaN, outside [min|max]), at a lock-step bench's
            # ten frames per rig step.
            for sig_name, lo, hi, _tol in self._ranges[msg.frame_id]:
                value = values[sig_name]
                if not lo <= value <= hi:
                    raise ValueError(f'signal "{sig_name}" value {value} is outside [{lo}, {hi}]')
            data = bytearray(msg.encode(values, scaling=True, padding=False, strict=False))
        except (cantools.database.EncodeError, KeyError, ValueError, TypeError) as e:
            raise SignalRangeError(f'Cannot encode message "{name}": {e}') from e
        data[-1] = crc8_sae_j1850(bytes(data[:-1]))
        return bytes(data)

    def encode_message(
        self, name: str, signals: Mapping[str, float | int | bool], counter: int, timestamp: float = 0.0
    ) -> can.Message:
        """:meth:`encode` wrapped in a checked ``can.Message`` ready to send."""
        data = self.encode(name, signals, counter)
        return can.Message(
            arbitration_id=self.frame_id(name),
            data=data,
            is_extended_id=False,
            timestamp=timestamp,
            check=True,
        )

    # --- decode -----------------------------------------------------------------------------
    def check_frame(self, frame_id: int, data: bytes | bytearray) -> DbcMessage:
        """Check id, length and CRC of a raw frame; return its DBC message."""
        msg = self._by_id.get(frame_id)
        if msg is None:
            raise UnknownFrameError(f"Frame id 0x{frame_id:03X} is not defined in {self.dbc_path.name}")
        if len(data) != msg.length:
            raise FrameLengthError(
                f'DLC of message "{msg.name}" (0x{frame_id:03X}) was {len(data)} but it should be {msg.length}'
            )
        crc = crc8_sae_j1850(bytes(data[:-1]))
        if crc != data[-1]:
            raise CrcError(
                f'CRC of message "{msg.name}" (0x{frame_id:03X}) was 0x{data[-1]:02X} but it should be 0x{crc:02X}'
            )
        return msg

    def decode(self, frame_id: int, data: bytes | bytearray, timestamp: float = 0.0) -> DecodedFrame:
        """Strictly decode one frame (id, length, CRC and signal ranges checked)."""
        msg = self.check_frame(frame_id, data)
        decoded = msg.decode(
            bytes(data), decode_choices=False, scaling=True, allow_truncated=False, allow_excess=False
        )
        signals = {k: float(v) for k, v in decoded.items()}  # type: ignore[arg-type]
        for sig_name, lo, hi, tol in self._ranges[frame_id]:
            value = signals[sig_name]
            if value < lo - tol or value > hi + tol:
                raise SignalRangeError(
                    f'Expected signal "{sig_name}" value in [{lo}, {hi}] in message "{msg.name}", but got {value}.'
                )
        counter = int(signals.pop(COUNTER_SIGNAL))
        signals.pop(CRC_SIGNAL, None)
        return DecodedFrame(msg.name, frame_id, signals, counter, timestamp)

    def decode_message(self, message: can.Message) -> DecodedFrame:
        """Strictly decode a python-can message (extended ids, RTR and FD frames are unknown)."""
        if message.is_extended_id or message.is_remote_frame or message.is_fd or message.is_error_frame:
            raise UnknownFrameError(
                f"Frame 0x{message.arbitration_id:03X} is not a classic standard-id data frame of the rig"
            )
        return self.decode(message.arbitration_id, message.data, message.timestamp)


class TxCounter:
    """Rolling 8-bit counters for the frames one node transmits."""

    def __init__(self) -> None:
        self._next: dict[str, int] = {}

    def next(self, name: str) -> int:
        """Counter value for the next transmission of ``name``."""
        value = self._next.get(name, 0)
        self._next[name] = (value + 1) % COUNTER_MODULO
        return value


class CounterTracker:
    """Checks the rolling counters of received frames.

    A counter equal to the last one, or up to half the modulo behind it, is a repeated or
    replayed frame: :meth:`check` raises :class:`CounterError`. A jump ahead is accepted (the
    frame is fresh) and the number of missed frames is returned so the caller can count it.
    """

    #: Counters this far behind the last one (mod 256) are treated as replays.
    REPLAY_WINDOW = COUNTER_MODULO // 2

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def reset(self, frame_id: int | None = None) -> None:
        """Forget the last counter (all frames, or one), e.g. after a link outage."""
        if frame_id is None:
            self._last.clear()
        else:
            self._last.pop(frame_id, None)

    def check(self, frame: DecodedFrame) -> int:
        """Accept ``frame`` and return the number of frames missed before it."""
        last = self._last.get(frame.frame_id)
        if last is None:
            self._last[frame.frame_id] = frame.counter
            return 0
        delta = (frame.counter - last) % COUNTER_MODULO
        if delta == 0 or delta >= self.REPLAY_WINDOW:
            raise CounterError(
                f'Counter of message "{frame.name}" (0x{frame.frame_id:03X}) was {frame.counter} '
                f"after {last}: repeated or replayed frame"
            )
        self._last[frame.frame_id] = frame.counter
        return delta - 1
