"""One emulated CiA 402 drive: a python canopen ``LocalNode`` with the 402 state machine on a plant axis.

:class:`EmulatedDrive` is the slave side of what :mod:`gateway.drives.cia402` masters: its object
dictionary comes from a shipped EDS (``simrig/eds/*.eds``); SDO and NMT are canopen's
``SdoServer`` / ``NmtSlave`` (producer heartbeat from 0x1017 included); on NMT start it reads its
own PDO configuration (0x1400/0x1600, 0x1800/0x1A00 as the master wrote them) and from then on
decodes RPDOs and sends TPDOs by that mapping, every ``event timer`` of rig time. It honours
0x1016 (consumer heartbeat): the master silent for the consumer time -> EMCY 0x8130 and the
0x6007 abort-connection action (3 = quick stop). A latched fault of the axis (overload, stall)
puts it in FAULT with an EMCY; a clamped setpoint raises the limit EMCY 0x8612 as a warning.

Driven by :meth:`step` once per rig step (the node feeds it received frames through
:meth:`notify`); the heartbeat-consumer check uses the wall clock, as a real drive's does.
"""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import can
import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from gateway.contract.p402 import (
    FAULT_RESET,
    PROFILE_VELOCITY_MODE,
    STATUSWORD,
    State402,
    next_state,
)

logger = logging.getLogger(__name__)

EMCY_HEARTBEAT = 0x8130
EMCY_LIMIT = 0x8612
ABORT_VALUE_RANGE = 0x06090030
PDO_DISABLED = 0x80000000


class DriveAxis(Protocol):
    """The plant side of one drive (drive units in, drive units out)."""

    def command(self, enabled: bool, quick_stop: bool, target_units: int) -> None: ...
    def actual(self) -> tuple[int, int, int]: ...  # position, velocity (drive units), torque (per mille)
    def fault_code(self) -> int: ...  # EMCY code of a latched fault, 0 if none
    def warning_code(self) -> int: ...  # EMCY code of a live warning, 0 if none
    def reset(self) -> None: ...
    def stopped(self) -> bool: ...


@dataclass
class DriveQuirks:
    """Misbehaviour for tests: a drive that boots late, never answers, refuses an object, faults."""

    bootup_delay_s: float = 0.0  # wall time between NMT reset and the boot-up message
    silent: bool = False  # answers nothing at all (no boot-up, no SDO, no heartbeat)
    refuse_index: int | None = None  # an SDO write to this index aborts (value range)
    fault_at_boot: int = 0  # EMCY code of a fault present from power-up (cleared by a fault reset)


class EmulatedDrive:
    """A CiA 402 slave in profile velocity mode over one :class:`DriveAxis`."""

    def __init__(self, network: canopen.Network, node_id: int, eds: str | Path, axis: DriveAxis,
                 name: str, quirks: DriveQuirks | None = None) -> None:
        self.name = name
        self.axis = axis
        self.quirks = quirks or DriveQuirks()
        self.node = canopen.LocalNode(node_id, str(eds))
        network.add_node(self.node)
        self.network = network
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self.state = State402.SWITCH_ON_DISABLED
        self.mode = 0
        self.controlword = 0
        self.target = 0
        self.fault_code = self.quirks.fault_at_boot
        self.active_emcy: set[int] = set()
        self.emcy_sent = 0
        self.heartbeat_timeouts = 0
        self._nmt_seen = "INITIALISING"
        self._bootup_due_mono: float | None = time.monotonic() + self.quirks.bootup_delay_s
        self._rpdos: dict[int, list[tuple[int, int, bool]]] = {}
        self._tpdos: list[tuple[int, list[tuple[int, int]], int]] = []
        self._steps = 0
        self._consumer: tuple[int, float] | None = None
        self._master_beat_mono: float | None = None
        self._consumer_tripped = False
        self._sdo_controlword: int | None = None

    # --- object dictionary ----------------------------------------------------------------------
    def _on_read(self, index: int, subindex: int, od: ODVariable) -> int | None:
        pos, vel, torque = self.axis.actual()
        live = {0x6041: STATUSWORD[self.state], 0x6061: self.mode, 0x6064: pos, 0x606C: vel, 0x6077: torque,
                0x603F: self.fault_code, 0x6040: self.controlword, 0x60FF: self.target}
        return live.get(index)

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        if self.quirks.refuse_index == index:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        if index == 0x6060:
            mode = struct.unpack("<b", data)[0]
            if mode != PROFILE_VELOCITY_MODE:
                raise SdoAbortedError(ABORT_VALUE_RANGE)  # only profile velocity is emulated
            self.mode = mode
        elif index == 0x6040:  # applied by the next step (SDO may arrive on another thread)
            self._sdo_controlword = struct.unpack("<H", data)[0]
        elif index == 0x60FF:
            self.target = struct.unpack("<i", data)[0]
        elif index == 0x1016 and subindex == 1:
            value = struct.unpack("<I", data)[0]
            producer, ms = value >> 16 & 0x7F, value & 0xFFFF
            self._consumer = (producer, ms / 1000.0) if ms and producer else None
            self._master_beat_mono = None
            if self._consumer is not None:
                self.network.subscribe(0x700 + producer, self._on_master_heartbeat)

    def _raw(self, index: int, sub: int, fmt: str) -> int:
        return int(struct.unpack(fmt, self.node.get_data(index, sub))[0])

    def serve_sdo_on(self, sdo_network: canopen.Network) -> None:
        """Answer SDO requests on ``sdo_network`` (its own notifier thread) instead of in :meth:`step`."""
        sdo = self.node.sdo
        self.network.unsubscribe(sdo.rx_cobid, sdo.on_request)
        sdo.network = sdo_network
        if not self.quirks.silent:
            sdo_network.subscribe(sdo.rx_cobid, sdo.on_request)

    # --- frames in --------------------------------------------------------------------------------
    def notify(self, msg: can.Message) -> None:
        """A received frame (the node routes every CANopen id here)."""
        if self.quirks.silent or msg.is_remote_frame:
            return
        self.network.notify(msg.arbitration_id, bytearray(msg.data), msg.timestamp)
        if msg.arbitration_id == 0x000:  # NMT: act at once (a lock-step rig may not be stepping yet)
            self._nmt_step(time.monotonic())

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._master_beat_mono = time.monotonic()
        if self._consumer_tripped:
            self._consumer_tripped = False
            self._clear_emcy(EMCY_HEARTBEAT)

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.node.nmt.state != "OPERATIONAL":
            return
        entries = self._rpdos[can_id]
        if len(data) != sum(bits for _, bits, _ in entries) // 8:
            return  # wrong length: a real drive ignores it (and may raise EMCY 0x8210)
        offset = 0
        for index, bits, signed in entries:
            n = bits // 8
            value = int.from_bytes(data[offset:offset + n], "little", signed=signed)
            offset += n
            if index == 0x6040:
                self._on_controlword(value)
            elif index == 0x60FF:
                self.target = value

    def _on_controlword(self, word: int) -> None:
        rising_reset = word & FAULT_RESET and not self.controlword & FAULT_RESET
        self.controlword = word
        if self.state is State402.FAULT:
            if rising_reset:
                self.axis.reset()
                self.fault_code = self.axis.fault_code()
                if not self.fault_code:
                    self.state = State402.SWITCH_ON_DISABLED
                    self._clear_all_emcy()
            return
        self.state = next_state(self.state, word, False)

    # --- NMT ------------------------------------------------------------------------------------
    def _nmt_step(self, now_mono: float) -> None:
        nmt = self.node.nmt
        state = nmt.state
        if state == "INITIALISING" and self._nmt_seen != "INITIALISING":
            self._bootup_due_mono = now_mono + self.quirks.bootup_delay_s  # reset (communication)
            self._reset_communication()
        self._nmt_seen = state
        if state == "INITIALISING" and self._bootup_due_mono is not None and now_mono >= self._bootup_due_mono:
            self._bootup_due_mono = None
            if not self.quirks.silent:
                nmt.send_command(0x82)  # boot-up message (0x700 + id, 0x00)
                nmt.send_command(0x80)  # -> PRE-OPERATIONAL; the 0x1017 heartbeat starts
                self._nmt_seen = nmt.state
                if self.fault_code:
                    self._enter_fault(self.fault_code)
        if state == "OPERATIONAL" and not self._tpdos:
            self._read_pdo_config()
        elif state != "OPERATIONAL" and self._tpdos:
            self._stop_pdos()

    def _reset_communication(self) -> None:
        """NMT reset communication: the communication objects (0x1000-0x1FFF) back to their EDS values."""
        self._stop_pdos()
        for index in [i for i in self.node.data_store if 0x1000 <= i <= 0x1FFF]:
            del self.node.data_store[index]
        self.node.nmt.stop_heartbeat()
        self._consumer = None

    def _stop_pdos(self) -> None:
        for cob in self._rpdos:
            self.network.unsubscribe(cob, self._on_rpdo)
        self._rpdos.clear()
        self._tpdos.clear()

    def _mapping(self, index: int) -> list[tuple[int, int]]:
        count = self._raw(index, 0, "<B")
        entries = [self._raw(index, k, "<I") for k in range(1, count + 1)]
        return [(e >> 16, e & 0xFF) for e in entries]

    def _read_pdo_config(self) -> None:
        od = self.node.object_dictionary
        for i in range(4):
            cob = self._raw(0x1400 + i, 1, "<I")
            if not cob & PDO_DISABLED:
                cob &= 0x7FF
                signed = (2, 3, 4)  # INTEGER8/16/32
                self._rpdos[cob] = [(idx, bits, od[idx].data_type in signed) for idx, bits in self._mapping(0x1600 + i)]
                self.network.subscribe(cob, self._on_rpdo)
        for i in range(4):
            cob = self._raw(0x1800 + i, 1, "<I")
            if not cob & PDO_DISABLED:
                event_ms = self._raw(0x1800 + i, 5, "<H")
                self._tpdos.append((cob & 0x7FF, self._mapping(0x1A00 + i), max(1, round(event_ms / 20.0))))

    # --- faults and EMCY --------------------------------------------------------------------------
    def _emcy(self, code: int) -> None:
        if code in self.active_emcy:
            return
        self.active_emcy.add(code)
        self.emcy_sent += 1
        logger.warning("%s drive (node %d): EMCY 0x%04X", self.name, self.node.id, code)
        self.node.emcy.send(code, 0x01 if code != EMCY_LIMIT else 0x80)

    def _clear_emcy(self, code: int) -> None:
        self.active_emcy.discard(code)
        if not self.active_emcy:
            self.node.emcy.reset()

    def _clear_all_emcy(self) -> None:
        if self.active_emcy:
            self.active_emcy.clear()
            self.node.emcy.reset()

    def _enter_fault(self, code: int) -> None:
        self.state = State402.FAULT
        self.fault_code = code
        self._emcy(code)

    # --- one rig step ---------------------------------------------------------------------------
    def step(self, now_mono: float | None = None) -> None:
        """Before the physics: NMT, heartbeat consumer, faults; then command the axis."""
        now = time.monotonic() if now_mono is None else now_mono
        self._nmt_step(now)
        if self._sdo_controlword is not None:
            word, self._sdo_controlword = self._sdo_controlword, None
            self._on_controlword(word)
        beat = self._master_beat_mono
        if self._consumer is not None and beat is not None and not self._consumer_tripped \
                and now - beat > self._consumer[1]:
            self._heartbeat_lost()
        code = self.axis.fault_code()
        if code and self.state is not State402.FAULT:
            self._enter_fault(code)
        warning = self.axis.warning_code()
        if warning:
            self._emcy(warning)
        elif EMCY_LIMIT in self.active_emcy:
            self._clear_emcy(EMCY_LIMIT)
        if self.state is State402.QUICK_STOP_ACTIVE and self.axis.stopped() and self._quick_stop_option() in (1, 2):
            self.state = State402.SWITCH_ON_DISABLED  # quick stop option 1/2: stopped -> switch on disabled
        enabled = self.state is State402.OPERATION_ENABLED and self.mode == PROFILE_VELOCITY_MODE
        self.axis.command(enabled, self.state is State402.QUICK_STOP_ACTIVE, self.target if enabled else 0)

    def _quick_stop_option(self) -> int:
        return self._raw(0x605A, 0, "<h")

    def _heartbeat_lost(self) -> None:
        self._consumer_tripped = True
        self.heartbeat_timeouts += 1
        option = self._raw(0x6007, 0, "<h")
        logger.warning("%s drive (node %d): master heartbeat lost, abort connection option %d", self.name,
                       self.node.id, option)
        self._emcy(EMCY_HEARTBEAT)
        if option == 1:
            self._enter_fault(EMCY_HEARTBEAT)
        elif option == 2:
            self.state = State402.SWITCH_ON_DISABLED
        elif option == 3:
            self.state = next_state(self.state, 0x0002, False)  # quick stop

    def transmit(self) -> None:
        """After the physics: the TPDOs that are due (by their event timer, in rig steps)."""
        self._steps += 1
        if self.quirks.silent or self.node.nmt.state != "OPERATIONAL":
            return
        pos, vel, torque = self.axis.actual()
        live = {0x6041: (STATUSWORD[self.state], "<H"), 0x6064: (pos, "<i"), 0x606C: (vel, "<i"),
                0x6077: (torque, "<h"), 0x6061: (self.mode, "<b"), 0x603F: (self.fault_code, "<H")}
        for cob, entries, every in self._tpdos:
            if self._steps % every:
                continue
            data = b"".join(struct.pack(live[idx][1], live[idx][0]) for idx, _ in entries if idx in live)
            self.network.send_message(cob, data)
