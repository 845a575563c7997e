"""The gateway's CAN transmit side: drive commands, single frames and built frames, with counters.

Every frame the gateway sends goes through :class:`CanTransmitter`, on the control thread. It
owns the transmit counters (``TxCounter``: the DBC's rolling counter per frame) and counts what
went wrong in the health telemetry: an encode error is our own bug and sends nothing (never a
wrong frame); a failed send reports the link as lost, and the rest of a batch is not tried.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import can

from gateway.canlink import CanLink
from gateway.contract.codec import RigCodec, TxCounter
from gateway.contract.errors import LinkError, RigbusError
from gateway.control import DriveCommands
from gateway.drives import DriveProfile
from gateway.health import Health

logger = logging.getLogger(__name__)


class CanTransmitter:
    """Encodes and sends on ``link``; ``on_send_failed(cause)`` is called when a send fails."""

    def __init__(self, codec: RigCodec, tx: TxCounter, link: CanLink, drives: DriveProfile, health: Health,
                 on_send_failed: Callable[[str], None]) -> None:
        self.codec, self.tx, self.link, self.drives, self.health = codec, tx, link, drives, health
        self._on_send_failed = on_send_failed

    def send_commands(self, commands: DriveCommands) -> None:
        """The hoist and top-drive parts through the drive profile, the pump on the DBC; nothing if the link is down."""
        if not self.link.up:
            return
        try:
            frames = self.drives.encode(commands)
        except (RigbusError, ValueError) as e:  # an encode error is our bug: never send a wrong frame
            self.health.bus_errors["encode"] += 1
            logger.error("drive commands not encoded (%s): %s", commands, e)
            frames = []
        for msg in frames:
            if self.send_msg(f"0x{msg.arbitration_id:03X}", msg) is None:
                return  # the link failed: the rest would fail too
        if commands.pump is not None:
            self.send_frame("PUMP_CMD", commands.pump)

    def send_frame(self, name: str, signals: dict[str, Any]) -> bool | None:
        """Encode and send one frame: True if sent, False if not (link down, encode error), None if the send failed."""
        if not self.link.up:
            return False
        try:
            msg = self.codec.encode_message(name, signals, self.tx.next(name))
        except RigbusError as e:  # an encode error is our bug: never send a wrong frame
            self.health.bus_errors["encode"] += 1
            logger.error("%s not encoded (%s): %s", name, signals, e)
            return False
        return self.send_msg(name, msg)

    def send_msg(self, name: str, msg: can.Message) -> bool | None:
        """Send one built frame: True if sent, False if the link is down, None if the send failed."""
        if not self.link.up:
            return False
        try:
            self.link.send(msg)
            self.health.frames_tx += 1
            return True
        except LinkError as e:
            self.health.bus_errors["send"] += 1
            logger.error("%s not sent: %s", name, e)
            self._on_send_failed(str(e))
            return None
