"""The ``cia402`` drive profile: hoist and top drive as CANopen CiA 402 nodes (profile velocity mode).

Master side, with python ``canopen`` for NMT and SDO (its :class:`canopen.Network` sends through the
gateway's own CAN link; we feed it the frames it needs). Per axis (:class:`Axis`):

* boot on its own thread (:mod:`gateway.drives.cia402_boot`), retried per ``[drives.cia402]``;
  until a node is operational the axis reports ``boot:<axis>`` and sends no PDO;
* RPDO1 (0x200 + id): controlword + target velocity, every control cycle; the controlword walks
  the 402 state machine (:func:`gateway.contract.p402.controlword`): enable -> shutdown / switch on
  / enable operation, disable -> quick stop, fault reset only on the ``reset`` pulse of ``cmd/reset``;
* TPDO1 (0x180 + id): statusword, velocity actual, torque actual; TPDO2 (0x280 + id): position
  actual. TPDO2 completes the axis' ``HOIST_STATUS`` / ``TOPDRIVE_STATUS`` map (converted to
  m, m/s, rpm, N.m through ``[drives.hoist]`` / ``[drives.topdrive]``);
* heartbeat: we produce ours on 0x700 + gateway_node_id every ``heartbeat_period_s`` (from the
  control loop, so a stuck loop goes silent and the drives quick-stop); a drive heartbeat older
  than ``heartbeat_timeout_s`` is the condition ``heartbeat:<axis>``; a boot-up or a node that
  left OPERATIONAL is booted again;
* EMCY (0x080 + id): each active code is the condition ``emcy:<axis>:0x....`` until the drive
  sends the error reset (code 0x0000).

Frames are checked strictly (length, no RTR); a bad one is counted in ``bad_frames`` and dropped.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import can
import canopen

from gateway.contract import cobid
from gateway.contract.codec import DecodedFrame, RigCodec, TxCounter
from gateway.contract.errors import DriveError, LinkError
from gateway.contract.p402 import State402, controlword, decode_statusword
from gateway.contract.states import DriveState, HoistFault, TopdriveFault
from gateway.drives.base import DriveProfile, SendFrame
from gateway.drives.cia402_boot import BootTarget, configure_drive

if TYPE_CHECKING:
    from gateway.config import GatewayConfig
    from gateway.control import DriveCommands

logger = logging.getLogger(__name__)

NMT_OPERATIONAL = 0x05
INT32 = (-(2**31), 2**31 - 1)


class _LinkNetwork(canopen.Network):
    """A canopen Network that sends through the gateway's CAN link instead of owning a bus."""

    def __init__(self, send: SendFrame) -> None:
        super().__init__(None)
        self._send = send

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._send(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False,
                               is_remote_frame=remote))


@dataclass
class Axis:
    """What the gateway knows about one CiA 402 node."""

    name: str  # "hoist" | "topdrive"
    node: canopen.RemoteNode
    status_frame: str  # the DBC status map this axis fills
    rated_torque_nm: float
    booted: bool = False
    booting: bool = False
    boot_error: str = ""
    boot_attempts: int = 0
    statusword: int | None = None
    velocity_units: int = 0
    torque_permille: int = 0
    position_units: int | None = None
    heartbeat_mono_s: float | None = None
    nmt_state: int | None = None
    emcy: dict[int, int] = field(default_factory=dict)  # active code -> error register
    emcy_total: int = 0
    bootup: threading.Event = field(default_factory=threading.Event)
    reboot: threading.Event = field(default_factory=threading.Event)

    @property
    def state(self) -> State402 | None:
        return None if self.statusword is None else decode_statusword(self.statusword)


class Cia402Profile(DriveProfile):
    """Hoist and top drive as CiA 402 nodes."""

    name = "cia402"
    #: Pause of a boot thread while the CAN link is down, s.
    LINK_WAIT_S = 0.1

    def __init__(self, cfg: GatewayConfig, codec: RigCodec, tx: TxCounter, send: SendFrame) -> None:
        super().__init__(cfg, codec, tx, send)
        d = cfg.drives
        self.c = d.cia402
        self.network = _LinkNetwork(send)
        self.axes: dict[str, Axis] = {}
        for name, axis_cfg, frame in (("hoist", d.hoist, "HOIST_STATUS"), ("topdrive", d.topdrive, "TOPDRIVE_STATUS")):
            node = canopen.RemoteNode(axis_cfg.node_id, canopen.ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = self.c.sdo_timeout_s
            self.network.add_node(node)
            self.axes[name] = Axis(name, node, frame, axis_cfg.rated_torque_nm)
        self._ids: dict[int, tuple[Axis, str]] = {}
        for axis in self.axes.values():
            for service, cob in cobid.node_ids(axis.node.id).items():
                self._ids[cob] = (axis, service)
        self._own_heartbeat = cobid.HEARTBEAT + self.c.gateway_node_id
        self._ids[self._own_heartbeat] = (self.axes["hoist"], "OWN")
        self._ids[cobid.NMT] = (self.axes["hoist"], "OWN")
        self.bad_frames: Counter[str] = Counter()
        self._next_heartbeat_s = 0.0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        for axis in self.axes.values():
            thread = threading.Thread(target=self._boot_loop, args=(axis,), name=f"cia402-boot-{axis.name}",
                                      daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self._stop.set()
        for axis in self.axes.values():
            axis.reboot.set()
            axis.bootup.set()
        for thread in self._threads:
            thread.join(timeout=2.0)

    def _boot_loop(self, axis: Axis) -> None:
        """Boot ``axis``; retry ``boot_retries`` times, then keep retrying every boot_retry_interval_s."""
        c = self.c
        while not self._stop.is_set():
            if axis.booted:
                axis.reboot.wait()
                axis.reboot.clear()
                continue
            axis.booting = True
            try:
                configure_drive(BootTarget(axis.name, axis.node, axis.rated_torque_nm, axis.bootup), c, self._stop)
            except DriveError as e:
                if isinstance(e.__cause__, LinkError):  # no CAN link yet: not the drive's fault, wait for it
                    self._stop.wait(self.LINK_WAIT_S)
                    continue
                axis.boot_attempts += 1
                axis.boot_error = str(e)
                logger.error("boot of %s failed (attempt %d): %s", axis.name, axis.boot_attempts, e)
                pause = 0.05 if axis.boot_attempts % max(1, c.boot_retries) else c.boot_retry_interval_s
                self._stop.wait(pause)
                continue
            finally:
                axis.booting = False
            if self._stop.is_set():
                return
            axis.boot_attempts += 1
            axis.boot_error = ""
            axis.heartbeat_mono_s = time.monotonic()  # supervised from now on: 0x1017 was just written
            axis.booted = True

    # --- frames in ------------------------------------------------------------------------------
    def owns(self, arbitration_id: int) -> bool:
        return arbitration_id in self._ids

    def wall_time_frame(self, arbitration_id: int) -> bool:
        # CANopen's own timing (heartbeat, EMCY, SDO) is wall time; the TPDOs belong to a rig step.
        entry = self._ids.get(arbitration_id)
        return entry is not None and entry[1] not in ("TPDO1", "TPDO2")

    def _bad(self, kind: str, msg: can.Message) -> list[DecodedFrame]:
        self.bad_frames[kind] += 1
        logger.debug("dropped CANopen frame 0x%03X (%s): %s", msg.arbitration_id, kind, bytes(msg.data).hex())
        return []

    def on_frame(self, msg: can.Message, now_mono_s: float) -> list[DecodedFrame]:
        axis, service = self._ids[msg.arbitration_id]
        if msg.is_remote_frame or msg.is_extended_id or service in ("OWN", "RPDO1", "SDO_RX"):
            return []  # our own frames seen back, or another master talking to the drive
        data = bytes(msg.data)
        if service == "HEARTBEAT":
            if len(data) != 1:
                return self._bad("heartbeat_length", msg)
            self._on_heartbeat(axis, data[0] & 0x7F, now_mono_s, msg)
        elif service == "EMCY":
            if len(data) != 8:
                return self._bad("emcy_length", msg)
            code, register = struct.unpack_from("<HB", data)
            self._on_emcy(axis, code, register)
        elif service == "SDO_TX":
            if axis.booting:  # only the boot's own transfers (another master's replies are not ours)
                self.network.notify(msg.arbitration_id, bytearray(data), msg.timestamp)
        elif service == "TPDO1":
            if len(data) != 8:
                return self._bad("tpdo_length", msg)
            axis.statusword, axis.velocity_units, axis.torque_permille = struct.unpack("<Hih", data)
        elif service == "TPDO2":
            if len(data) != 4:
                return self._bad("tpdo_length", msg)
            axis.position_units = struct.unpack("<i", data)[0]
            if axis.statusword is not None and axis.booted:
                return [self._status_frame(axis, msg)]
        return []

    def _on_heartbeat(self, axis: Axis, state: int, now_mono_s: float, msg: can.Message) -> None:
        axis.heartbeat_mono_s = now_mono_s
        previous, axis.nmt_state = axis.nmt_state, state
        if state == 0:
            axis.bootup.set()
        if axis.booting:
            return
        if axis.booted and (state == 0 or (state != NMT_OPERATIONAL and previous == NMT_OPERATIONAL)):
            logger.error("%s (node %d) left OPERATIONAL (heartbeat state 0x%02X): booting it again",
                         axis.name, axis.node.id, state)
            axis.booted = False
            axis.statusword = None
            axis.reboot.set()

    def _on_emcy(self, axis: Axis, code: int, register: int) -> None:
        axis.emcy_total += 1
        if code == 0:
            if axis.emcy:
                logger.warning("%s: EMCY error reset (cleared %s)", axis.name,
                               ", ".join(f"0x{c:04X}" for c in axis.emcy))
            axis.emcy.clear()
            return
        if code not in axis.emcy:
            logger.error("%s: EMCY 0x%04X (error register 0x%02X)", axis.name, code, register)
        axis.emcy[code] = register

    def _status_frame(self, axis: Axis, msg: can.Message) -> DecodedFrame:
        state = axis.state
        faulted = state in (State402.FAULT, State402.FAULT_REACTION_ACTIVE)
        dbc_state = (DriveState.FAULT if faulted else DriveState.ENABLED if state is State402.OPERATION_ENABLED
                     else DriveState.DISABLED)
        d = self.cfg.drives
        if axis.name == "hoist":
            signals = {"position": d.hoist.units_to_m(axis.position_units or 0),
                       "velocity": d.hoist.units_to_m_s(axis.velocity_units), "state": int(dbc_state),
                       "fault": int(HoistFault.DRIVE_FAULT) if faulted else 0}
        else:
            signals = {"rpm": d.topdrive.units_to_rpm(axis.velocity_units),
                       "torque": d.topdrive.permille_to_nm(axis.torque_permille), "state": int(dbc_state),
                       "fault": int(TopdriveFault.DRIVE_FAULT) if faulted else 0}
        return DecodedFrame(axis.status_frame, msg.arbitration_id, signals, 0, msg.timestamp)

    # --- frames out -----------------------------------------------------------------------------
    def encode(self, commands: DriveCommands) -> list[can.Message]:
        d = self.cfg.drives
        out = []
        for axis, signals in ((self.axes["hoist"], commands.hoist), (self.axes["topdrive"], commands.topdrive)):
            if signals is None or not axis.booted or axis.state is None:
                continue  # PDOs only to an operational node whose state we know
            enable = bool(signals["enable"])
            word = controlword(axis.state, enable, bool(signals["reset"]))
            if axis.name == "hoist":
                target = d.hoist.m_s_to_units(float(signals["velocity_setpoint"]))
            else:
                target = d.topdrive.rpm_to_units(float(signals["rpm_setpoint"]))
            target = min(INT32[1], max(INT32[0], target)) if enable else 0
            out.append(can.Message(arbitration_id=cobid.RPDO1 + axis.node.id, data=struct.pack("<Hi", word, target),
                                   is_extended_id=False, check=True))
        return out

    def tick(self, now_mono_s: float) -> list[can.Message]:
        if now_mono_s < self._next_heartbeat_s:
            return []
        self._next_heartbeat_s = max(self._next_heartbeat_s + self.c.heartbeat_period_s, now_mono_s)
        return [can.Message(arbitration_id=self._own_heartbeat, data=bytes([NMT_OPERATIONAL]), is_extended_id=False)]

    # --- supervision ----------------------------------------------------------------------------
    def conditions(self, now_mono_s: float) -> tuple[str, ...]:
        out: list[str] = []
        for axis in self.axes.values():
            if not axis.booted:
                out.append(f"boot:{axis.name}")
            elif axis.heartbeat_mono_s is not None and now_mono_s - axis.heartbeat_mono_s > self.c.heartbeat_timeout_s:
                out.append(f"heartbeat:{axis.name}")
            out.extend(f"emcy:{axis.name}:0x{code:04X}" for code in sorted(axis.emcy))
        return tuple(out)

    def snapshot(self) -> dict[str, Any]:
        out: dict[str, Any] = {"profile": self.name, "bad_frames": dict(self.bad_frames)}
        for axis in self.axes.values():
            state = axis.state
            out[axis.name] = {
                "node_id": axis.node.id, "booted": axis.booted, "boot_error": axis.boot_error,
                "boot_attempts": axis.boot_attempts, "nmt_state": axis.nmt_state,
                "statusword": axis.statusword, "state": str(state) if state is not None else "",
                "emcy": ",".join(f"0x{code:04X}" for code in sorted(axis.emcy)), "emcy_total": axis.emcy_total,
            }
        return out
