"""The drive-profile template: how the gateway talks to its hoist and top drive.

Like python-can's ``BusABC``, one small class: a profile turns the control cycle's
:class:`~gateway.control.DriveCommands` (hoist ``velocity_setpoint/enable/reset``, top drive
``rpm_setpoint/enable/reset``) into CAN frames, and the drives' frames back into the
``HOIST_STATUS`` / ``TOPDRIVE_STATUS`` signal maps the control core already knows (position,
velocity, rpm, torque, state, fault). Everything above it (command gate, autodriller, safety
state machine, ``meas``, ``state/gateway``) is the same code for every profile. The registry
is :data:`gateway.drives.PROFILES`.

Threading: every method runs on the gateway's control thread, except that a profile may run its
own background work (the CiA 402 boot) that only sends through ``send``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import can

from gateway.contract.codec import DecodedFrame, RigCodec, TxCounter

if TYPE_CHECKING:
    from gateway.config import GatewayConfig
    from gateway.control import DriveCommands

#: Sends one frame on the gateway's CAN link (raises LinkError if it is down).
SendFrame = Callable[[can.Message], None]


class DriveProfile(ABC):
    """One way of talking to the hoist and top drive."""

    #: Registry name (``[drives] profile``, ``--drives``).
    name: ClassVar[str]

    def __init__(self, cfg: GatewayConfig, codec: RigCodec, tx: TxCounter, send: SendFrame) -> None:
        self.cfg = cfg
        self.codec = codec
        self.tx = tx
        self.send = send

    def start(self) -> None:  # noqa: B027 - optional hook
        """The gateway started (the link may not be up yet)."""

    def stop(self) -> None:  # noqa: B027 - optional hook
        """The gateway stops: end background work."""

    def owns(self, arbitration_id: int) -> bool:
        """Whether this profile decodes frames with this id itself (else the DBC codec does)."""
        return False

    def wall_time_frame(self, arbitration_id: int) -> bool:
        """Whether a frame is handled at once even while lock-step holds the rig's frames (heartbeat, SDO)."""
        return False

    def on_frame(self, msg: can.Message, now_mono_s: float) -> list[DecodedFrame]:
        """A frame this profile owns: the status maps it completes (possibly none)."""
        return []

    @abstractmethod
    def encode(self, commands: DriveCommands) -> list[can.Message]:
        """The frames that carry the hoist and top-drive parts of ``commands`` (None parts: nothing)."""

    def tick(self, now_mono_s: float) -> list[can.Message]:
        """Called often (every loop turn): frames due now, e.g. our heartbeat."""
        return []

    def conditions(self, now_mono_s: float) -> tuple[str, ...]:
        """Stop conditions of the drives right now (``heartbeat:hoist``, ``emcy:hoist:0x2310``...)."""
        return ()

    def snapshot(self) -> dict[str, Any]:
        """The ``drives`` map of ``state/gateway``."""
        return {"profile": self.name}
