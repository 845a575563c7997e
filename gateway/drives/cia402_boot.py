"""Boot and configure one CiA 402 drive by NMT and SDO (python ``canopen``), off the control loop.

:func:`configure_drive` is what the gateway writes into a drive, in order (``docs/drives.md``
lists it as the contract a real drive must accept): NMT reset communication -> wait for the
boot-up message -> pre-operational -> check 0x1000 (device type 402) and 0x6076 (rated torque)
-> PDO mapping (RPDO1 controlword + target velocity; TPDO1 statusword + velocity actual + torque
actual; TPDO2 position actual; every other PDO disabled) -> 0x1017 producer heartbeat -> 0x1016:01
consumer heartbeat of the gateway -> 0x6007 abort connection option -> 0x605A quick stop option
-> 0x6060 = profile velocity (read back on 0x6061) -> NMT start. Every SDO timeout or abort
becomes a :class:`~gateway.contract.errors.DriveError` naming the axis, node and object index.

It blocks (SDO round trips), so it runs on a boot thread of :class:`~gateway.drives.cia402.Cia402Profile`,
never on the control thread.
"""

from __future__ import annotations

import logging
import struct
import threading
from dataclasses import dataclass

import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from gateway.contract import cobid
from gateway.contract.errors import DriveError, LinkError
from gateway.contract.p402 import PROFILE_VELOCITY_MODE
from gateway.drives.config import Cia402Config

logger = logging.getLogger(__name__)

#: SDO abort codes meaning "this object / sub-index does not exist" (a PDO the drive does not have).
ABSENT_ABORTS = (0x06020000, 0x06090011)
PDO_DISABLED = 0x80000000  # COB-ID bit 31: PDO not valid
NO_RTR = 0x40000000  # COB-ID bit 30: no remote transmission request
NMT_START, NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION = 0x01, 0x80, 0x82
#: Our mapping: (communication index, mapping index, COB-ID base, [(index, sub, bits), ...]).
RPDO_MAP = ((0x1400, 0x1600, cobid.RPDO1, ((0x6040, 0, 16), (0x60FF, 0, 32))),)
TPDO_MAP = ((0x1800, 0x1A00, cobid.TPDO1, ((0x6041, 0, 16), (0x606C, 0, 32), (0x6077, 0, 16))),
            (0x1801, 0x1A01, cobid.TPDO2, ((0x6064, 0, 32),)))
#: PDOs we do not use and switch off so they cannot collide with anything (absent ones are skipped).
UNUSED_PDOS = (0x1401, 0x1402, 0x1403, 0x1802, 0x1803)


@dataclass
class BootTarget:
    """One drive to boot: its axis name, node, expected rated torque and the boot-up event."""

    axis: str
    node: canopen.RemoteNode
    rated_torque_nm: float
    bootup: threading.Event


class DriveConfigurator:
    """SDO helpers that turn every failure into a DriveError naming the object."""

    def __init__(self, target: BootTarget) -> None:
        self.t = target
        self.who = f"{target.axis} (node {target.node.id})"

    def write(self, index: int, sub: int, fmt: str, value: int, absent_ok: bool = False) -> bool:
        """SDO download; returns False if the object is absent and ``absent_ok``."""
        try:
            self.t.node.sdo.download(index, sub, struct.pack(fmt, value))
        except SdoAbortedError as e:
            if absent_ok and e.code in ABSENT_ABORTS:
                return False
            raise DriveError(f"{self.who}: SDO write 0x{index:04X}:{sub:02X} = {value} aborted: {e}", index) from e
        except SdoCommunicationError as e:
            raise DriveError(f"{self.who}: SDO write 0x{index:04X}:{sub:02X} timed out ({e})", index) from e
        except LinkError as e:
            raise DriveError(f"{self.who}: SDO write 0x{index:04X}:{sub:02X} not sent: {e}", index) from e
        return True

    def read(self, index: int, sub: int, fmt: str) -> int:
        try:
            data = self.t.node.sdo.upload(index, sub)
        except SdoAbortedError as e:
            raise DriveError(f"{self.who}: SDO read 0x{index:04X}:{sub:02X} aborted: {e}", index) from e
        except SdoCommunicationError as e:
            raise DriveError(f"{self.who}: SDO read 0x{index:04X}:{sub:02X} timed out ({e})", index) from e
        except LinkError as e:
            raise DriveError(f"{self.who}: SDO read 0x{index:04X}:{sub:02X} not sent: {e}", index) from e
        if len(data) != struct.calcsize(fmt):
            raise DriveError(f"{self.who}: SDO read 0x{index:04X}:{sub:02X} returned {len(data)} bytes, "
                             f"expected {struct.calcsize(fmt)}", index)
        return int(struct.unpack(fmt, data)[0])

    def nmt(self, command: int) -> None:
        try:
            self.t.node.nmt.send_command(command)
        except LinkError as e:
            raise DriveError(f"{self.who}: NMT command 0x{command:02X} not sent: {e}") from e

    def remap(self, com: int, mapping: int, cob: int, entries: tuple[tuple[int, int, int], ...], tpdo: bool,
              event_ms: int) -> None:
        """CiA 301 remap: disable (bit 31), sub 0 = 0, entries, sub 0 = count, enable."""
        cob_id = cob + self.t.node.id | (NO_RTR if tpdo else 0)
        self.write(com, 1, "<I", cob_id | PDO_DISABLED)
        self.write(com, 2, "<B", 0xFF)  # event driven: never on SYNC (0x080 is RIG_CLOCK here)
        if tpdo:
            self.write(com, 5, "<H", event_ms)
        self.write(mapping, 0, "<B", 0)
        for i, (index, sub, bits) in enumerate(entries, start=1):
            self.write(mapping, i, "<I", index << 16 | sub << 8 | bits)
        self.write(mapping, 0, "<B", len(entries))
        self.write(com, 1, "<I", cob_id)


def configure_drive(target: BootTarget, c: Cia402Config, stop: threading.Event) -> None:
    """Boot one drive into OPERATIONAL, configured; raises DriveError (never hangs: all bounded)."""
    d = DriveConfigurator(target)
    target.bootup.clear()
    d.nmt(NMT_RESET_COMMUNICATION)
    if not target.bootup.wait(c.boot_timeout_s) or stop.is_set():
        raise DriveError(f"{d.who}: no boot-up message (0x{cobid.HEARTBEAT + target.node.id:03X}) within "
                         f"{c.boot_timeout_s:g} s of NMT reset communication")
    d.nmt(NMT_PRE_OPERATIONAL)
    device_type = d.read(0x1000, 0, "<I")
    if device_type & 0xFFFF != 402:
        raise DriveError(f"{d.who}: 0x1000 device type 0x{device_type:08X} is not a CiA 402 drive", 0x1000)
    rated_mnm = d.read(0x6076, 0, "<I")
    if abs(rated_mnm - target.rated_torque_nm * 1000.0) > 0.01 * target.rated_torque_nm * 1000.0:
        raise DriveError(f"{d.who}: 0x6076 rated torque is {rated_mnm} mN.m but the gateway config says "
                         f"{target.rated_torque_nm:g} N.m (torque would be scaled wrong)", 0x6076)
    for com in UNUSED_PDOS:
        try:
            cob = d.read(com, 1, "<I")
        except DriveError as e:
            if isinstance(e.__cause__, SdoAbortedError) and e.__cause__.code in ABSENT_ABORTS:
                continue
            raise
        d.write(com, 1, "<I", cob | PDO_DISABLED, absent_ok=True)
    for com, mapping, cob, entries in RPDO_MAP:
        d.remap(com, mapping, cob, entries, tpdo=False, event_ms=0)
    for com, mapping, cob, entries in TPDO_MAP:
        d.remap(com, mapping, cob, entries, tpdo=True, event_ms=c.tpdo_event_ms)
    d.write(0x1017, 0, "<H", c.drive_heartbeat_ms)
    d.write(0x1016, 1, "<I", c.gateway_node_id << 16 | c.consumer_heartbeat_ms)
    d.write(0x6007, 0, "<h", c.abort_connection_option)
    d.write(0x605A, 0, "<h", c.quick_stop_option)
    d.write(0x6060, 0, "<b", PROFILE_VELOCITY_MODE)
    mode = d.read(0x6061, 0, "<b")
    if mode != PROFILE_VELOCITY_MODE:
        raise DriveError(f"{d.who}: 0x6061 mode display is {mode} after writing 0x6060 = 3 (profile velocity)",
                         0x6061)
    d.nmt(NMT_START)
    logger.warning("%s: configured, operational", d.who)
