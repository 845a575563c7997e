"""The simrig's hoist and top drive as two emulated CiA 402 drives (``simrig run --drives cia402``).

:class:`Cia402Drives` puts two :class:`~simrig.cia402_drive.EmulatedDrive` s (node 2 hoist, node 3
top drive, EDS files in ``simrig/eds``) on the rig node's bus and binds them to the same
:class:`~simrig.plant.LabRig` physics the rig.dbc drives use. Drive units are fixed by the
emulated drives' mechanics below; ``[drives.hoist]`` / ``[drives.topdrive]`` of the gateway default
to the same numbers. EMCY codes: hoist overload 0x2310, top-drive stall 0x7121, a clamped top-drive
setpoint 0x8612 (warning only), ``drive-fault:AXIS`` 0x5000, the rig e-stop FAULT with 0xFF01
(device specific: safe torque off, latched until the e-stop is released and the fault reset).
"""

from __future__ import annotations

import logging
import math
from importlib import resources
from pathlib import Path

import can
import canopen

from gateway.contract.states import DriveState, HoistFault, TopdriveFault
from simrig.cia402_drive import DriveQuirks, EmulatedDrive
from simrig.plant import LabRig

logger = logging.getLogger(__name__)

HOIST_NODE_ID, TOPDRIVE_NODE_ID = 2, 3
#: Mechanics of the emulated hoist drive (the gateway's [drives.hoist] defaults match).
HOIST_LEAD_M, HOIST_GEAR, POSITION_UNITS_PER_REV, VELOCITY_UNITS_PER_RPM = 0.005, 10.0, 4096.0, 10.0
HOIST_RATED_TORQUE_NM, TOPDRIVE_RATED_TORQUE_NM, TOPDRIVE_GEAR = 2.0, 10.0, 1.0
#: 0xFF01 is device specific (CiA 301 0xFF00-0xFFFF): the rig e-stop latched the drive's safe torque off.
EMCY_OVERLOAD, EMCY_STALL, EMCY_LIMIT, EMCY_ESTOP = 0x2310, 0x7121, 0x8612, 0xFF01
#: ``drive-fault:AXIS`` (the drive itself failed) -> CiA 301 0x5000 "device hardware".
EMCY_DRIVE_FAULT = 0x5000
GRAVITY_M_S2 = 9.81
INT16, INT32 = (-32768, 32767), (-(2**31), 2**31 - 1)


def eds_path(name: str) -> Path:
    """A shipped EDS file: ``hoist`` or ``topdrive``."""
    return Path(str(resources.files("simrig").joinpath("eds", f"{name}.eds")))


def _clamp(value: float, bounds: tuple[int, int]) -> int:
    return min(bounds[1], max(bounds[0], round(value)))


class HoistAxis:
    """The ball-screw hoist of the plant in drive units."""

    def __init__(self, rig: LabRig) -> None:
        self.rig = rig

    def command(self, enabled: bool, quick_stop: bool, target_units: int) -> None:
        rpm = target_units / VELOCITY_UNITS_PER_RPM
        self.rig.set_hoist_velocity(rpm / 60.0 / HOIST_GEAR * HOIST_LEAD_M)
        self.rig.enable_hoist(enabled)

    def actual(self) -> tuple[int, int, int]:
        s = self.rig.state
        pos = s.block_pos_m / HOIST_LEAD_M * HOIST_GEAR * POSITION_UNITS_PER_REV
        vel = s.hoist_vel_m_s / HOIST_LEAD_M * HOIST_GEAR * 60.0 * VELOCITY_UNITS_PER_RPM
        motor_nm = s.wob_kg * GRAVITY_M_S2 * HOIST_LEAD_M / (2.0 * math.pi) / HOIST_GEAR
        return _clamp(pos, INT32), _clamp(vel, INT32), _clamp(motor_nm / HOIST_RATED_TORQUE_NM * 1000.0, INT16)

    def fault_code(self) -> int:
        s = self.rig.state
        if s.hoist_state is DriveState.ESTOP:
            return EMCY_ESTOP
        if s.hoist_fault & HoistFault.DRIVE_FAULT:
            return EMCY_DRIVE_FAULT
        return EMCY_OVERLOAD if s.hoist_fault & HoistFault.OVERLOAD else 0

    def warning_code(self) -> int:
        return 0

    def reset(self) -> None:
        self.rig.reset_hoist()

    def stopped(self) -> bool:
        return abs(self.rig.state.hoist_vel_m_s) < 1e-9


class TopdriveAxis:
    """The top drive of the plant in drive units."""

    def __init__(self, rig: LabRig) -> None:
        self.rig = rig

    def command(self, enabled: bool, quick_stop: bool, target_units: int) -> None:
        self.rig.set_rpm(target_units / VELOCITY_UNITS_PER_RPM / TOPDRIVE_GEAR)
        self.rig.enable_topdrive(enabled)
        self.rig.quick_stop_topdrive(quick_stop)

    def actual(self) -> tuple[int, int, int]:
        s = self.rig.state
        vel = s.rpm * TOPDRIVE_GEAR * VELOCITY_UNITS_PER_RPM
        permille = s.torque_nm / TOPDRIVE_GEAR / TOPDRIVE_RATED_TORQUE_NM * 1000.0
        return 0, _clamp(vel, INT32), _clamp(permille, INT16)

    def fault_code(self) -> int:
        s = self.rig.state
        if s.topdrive_state is DriveState.ESTOP:
            return EMCY_ESTOP
        if s.topdrive_fault & TopdriveFault.DRIVE_FAULT:
            return EMCY_DRIVE_FAULT
        return EMCY_STALL if s.topdrive_fault & TopdriveFault.STALL else 0

    def warning_code(self) -> int:
        return EMCY_LIMIT if self.rig.state.topdrive_fault & TopdriveFault.LIMIT else 0

    def reset(self) -> None:
        self.rig.reset_topdrive()

    def stopped(self) -> bool:
        return abs(self.rig.state.rpm_true) < 1e-3


class Cia402Drives:
    """Hoist (node 2) and top drive (node 3) as CiA 402 slaves on ``bus``, over ``rig``."""

    def __init__(self, bus: can.BusABC, rig: LabRig, quirks: dict[str, DriveQuirks] | None = None,
                 sdo_bus: can.BusABC | None = None) -> None:
        quirks = quirks or {}
        self.network = canopen.Network(bus)  # never connect(): the rig node feeds it (no notifier thread)
        # SDO on a bus of its own with canopen's notifier thread: the SDO servers answer at once, as a
        # real drive's do, not at the next 20 ms rig step (a master polling 0x6041 sees changes in ms).
        # Without it, SDO requests are served by the rig steps like everything else (deterministic).
        self.sdo_network = canopen.Network(sdo_bus).connect() if sdo_bus is not None else None
        self.hoist = EmulatedDrive(self.network, HOIST_NODE_ID, eds_path("hoist"), HoistAxis(rig), "hoist",
                                   quirks.get("hoist"))
        self.topdrive = EmulatedDrive(self.network, TOPDRIVE_NODE_ID, eds_path("topdrive"), TopdriveAxis(rig),
                                      "topdrive", quirks.get("topdrive"))
        self.drives = (self.hoist, self.topdrive)
        if self.sdo_network is not None:
            for d in self.drives:
                d.serve_sdo_on(self.sdo_network)
        self.link_errors = 0
        # Every id a CiA 402 slave or its master uses here (the DBC ids stay with the rig node).
        self._ids = {0x000, *range(0x701, 0x780)}
        for d in self.drives:
            n = d.node.id  # (the TPDO / SDO-reply / EMCY ids too: the SDO bus' replies are seen here)
            self._ids |= {0x080 + n, 0x180 + n, 0x280 + n, 0x200 + n, 0x580 + n, 0x600 + n}

    def owns(self, arbitration_id: int) -> bool:
        return arbitration_id in self._ids

    def notify(self, msg: can.Message) -> None:
        try:
            for d in self.drives:
                d.notify(msg)
        except (can.CanError, OSError) as e:  # an SDO reply that cannot be sent: the link is gone
            self.link_errors += 1
            logger.debug("CANopen reply not sent: %s", e)

    def step(self) -> None:
        for d in self.drives:
            d.step()

    def transmit(self, silent: set[str] | frozenset[str] = frozenset()) -> None:
        """The drives' TPDOs; ``silent`` names the status frames a ``--fault status-silent`` mutes."""
        muted = {"HOIST_STATUS": self.hoist, "TOPDRIVE_STATUS": self.topdrive}
        try:
            for d in self.drives:
                if not any(muted[name] is d for name in silent):
                    d.transmit()
        except (can.CanError, OSError) as e:
            self.link_errors += 1
            logger.debug("TPDO not sent: %s", e)

    def close(self) -> None:
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        if self.sdo_network is not None:
            self.sdo_network.disconnect()
