"""CANopen COB-IDs of the CiA 402 drive profile (CiA 301 predefined connection set) beside rig.dbc.

The CiA 402 drives (default node ids 2 and 3) share the bus with the rig.dbc frames. Their
COB-IDs are chosen so nothing collides: :func:`collisions` checks them against the DBC and a test
keeps it so. SYNC (0x080) is the one predefined id rig.dbc already uses (RIG_CLOCK): the profile
never uses SYNC (every PDO is transmission type 0xFF, event driven), so a drive that also sees
RIG_CLOCK as a SYNC has no synchronous PDO to trigger with it.
"""

from __future__ import annotations

from collections.abc import Iterable

NMT = 0x000
SYNC = 0x080
EMCY = 0x080
TPDO1 = 0x180
TPDO2 = 0x280
RPDO1 = 0x200
SDO_TX = 0x580  # server (drive) -> client
SDO_RX = 0x600  # client -> server (drive)
HEARTBEAT = 0x700

#: The services a CiA 402 node uses in this profile, by name (base + node id).
NODE_SERVICES = {"EMCY": EMCY, "TPDO1": TPDO1, "TPDO2": TPDO2, "RPDO1": RPDO1, "SDO_TX": SDO_TX,
                 "SDO_RX": SDO_RX, "HEARTBEAT": HEARTBEAT}


def node_ids(node_id: int) -> dict[str, int]:
    """Every COB-ID node ``node_id`` uses here, by service name."""
    return {name: base + node_id for name, base in NODE_SERVICES.items()}


def collisions(node_id_list: Iterable[int], frame_ids: Iterable[int]) -> list[str]:
    """COB-IDs of the nodes (and their NMT / heartbeat peers) that equal a DBC frame id."""
    dbc = set(frame_ids)
    out = [f"node {n} {name} 0x{cob:03X}" for n in node_id_list for name, cob in node_ids(n).items() if cob in dbc]
    if NMT in dbc:
        out.append("NMT 0x000")
    return out
