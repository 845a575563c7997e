"""The ``rigbus`` drive profile: the hoist and top drive speak rig.dbc (HOIST_CMD / TOPDRIVE_CMD).

Their status frames (HOIST_STATUS, TOPDRIVE_STATUS) are ordinary DBC frames the codec decodes,
so this profile only encodes the two command frames (counter and CRC from the codec).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import can

from gateway.drives.base import DriveProfile

if TYPE_CHECKING:
    from gateway.control import DriveCommands


class RigbusProfile(DriveProfile):
    """Drives on rig.dbc frames."""

    name = "rigbus"

    def encode(self, commands: DriveCommands) -> list[can.Message]:
        out = []
        for frame, signals in (("HOIST_CMD", commands.hoist), ("TOPDRIVE_CMD", commands.topdrive)):
            if signals is not None:
                out.append(self.codec.encode_message(frame, signals, self.tx.next(frame)))
        return out
