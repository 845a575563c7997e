"""Write the EDS files of the simrig's emulated CiA 402 drives (``simrig/eds/*.eds``).

``python tools/make_eds.py`` regenerates them with python canopen's exporter; the files are
committed (package data) so the simrig and a real drive's setup read the same object list.
``tests/test_cia402_simrig.py`` checks that the shipped files hold every object the gateway writes.
"""

from __future__ import annotations

from pathlib import Path

import canopen
from canopen.objectdictionary import (
    INTEGER8,
    INTEGER16,
    INTEGER32,
    UNSIGNED8,
    UNSIGNED16,
    UNSIGNED32,
    ODArray,
    ODRecord,
    ODVariable,
)

OUT = Path(__file__).resolve().parent.parent / "simrig" / "eds"


def var(name: str, index: int, sub: int, dtype: int, access: str, default: int, pdo: bool = False) -> ODVariable:
    v = ODVariable(name, index, sub)
    v.data_type, v.access_type, v.default, v.pdo_mappable = dtype, access, default, pdo
    v.value = default
    return v


def record(od: canopen.ObjectDictionary, name: str, index: int, subs: list[ODVariable], array: bool = False) -> None:
    r = ODArray(name, index) if array else ODRecord(name, index)
    for v in subs:
        r.add_member(v)
    od.add_object(r)


def pdo_objects(od: canopen.ObjectDictionary, node_id: int) -> None:
    for i in range(4):  # RPDO1..4 communication + mapping
        cob = 0x200 + 0x100 * i + node_id | (0 if i == 0 else 0x80000000)
        record(od, f"RPDO {i + 1} communication parameter", 0x1400 + i, [
            var("Highest sub-index supported", 0x1400 + i, 0, UNSIGNED8, "const", 2),
            var("COB-ID used by RPDO", 0x1400 + i, 1, UNSIGNED32, "rw", cob),
            var("Transmission type", 0x1400 + i, 2, UNSIGNED8, "rw", 0xFF)])
        record(od, f"RPDO {i + 1} mapping parameter", 0x1600 + i, [
            var("Number of mapped objects", 0x1600 + i, 0, UNSIGNED8, "rw", 0),
            *[var(f"Mapped object {k}", 0x1600 + i, k, UNSIGNED32, "rw", 0) for k in range(1, 5)]])
    for i in range(4):  # TPDO1..4
        cob = 0x180 + 0x100 * i + node_id | 0x40000000 | (0 if i == 0 else 0x80000000)
        record(od, f"TPDO {i + 1} communication parameter", 0x1800 + i, [
            var("Highest sub-index supported", 0x1800 + i, 0, UNSIGNED8, "const", 5),
            var("COB-ID used by TPDO", 0x1800 + i, 1, UNSIGNED32, "rw", cob),
            var("Transmission type", 0x1800 + i, 2, UNSIGNED8, "rw", 0xFF),
            var("Inhibit time", 0x1800 + i, 3, UNSIGNED16, "rw", 0),
            var("Event timer", 0x1800 + i, 5, UNSIGNED16, "rw", 0)])
        record(od, f"TPDO {i + 1} mapping parameter", 0x1A00 + i, [
            var("Number of mapped objects", 0x1A00 + i, 0, UNSIGNED8, "rw", 1 if i == 0 else 0),
            var("Mapped object 1", 0x1A00 + i, 1, UNSIGNED32, "rw", 0x60410010 if i == 0 else 0),
            *[var(f"Mapped object {k}", 0x1A00 + i, k, UNSIGNED32, "rw", 0) for k in range(2, 5)]])


def drive_od(node_id: int, product: str, product_code: int, rated_torque_mnm: int) -> canopen.ObjectDictionary:
    od = canopen.ObjectDictionary()
    od.node_id = node_id
    od.bitrate = 500000
    info = od.device_information
    info.vendor_name, info.vendor_number = "rigbus simrig", 0x00000000
    info.product_name, info.product_number, info.revision_number = product, product_code, 1
    info.order_code = f"simrig-{product_code}"
    for rate in (125, 250, 500, 1000):
        info.allowed_baudrates.add(rate * 1000)
    info.simple_boot_up_slave = True
    info.nr_of_RXPDO = info.nr_of_TXPDO = 4
    for v in (
        var("Device type", 0x1000, 0, UNSIGNED32, "ro", 0x00020192),  # 402, servo drive
        var("Error register", 0x1001, 0, UNSIGNED8, "ro", 0),
        var("COB-ID SYNC message", 0x1005, 0, UNSIGNED32, "rw", 0x80),
        var("COB-ID EMCY", 0x1014, 0, UNSIGNED32, "rw", 0x80 + node_id),
        var("Producer heartbeat time", 0x1017, 0, UNSIGNED16, "rw", 0),
        var("Abort connection option code", 0x6007, 0, INTEGER16, "rw", 1),
        var("Error code", 0x603F, 0, UNSIGNED16, "ro", 0, pdo=True),
        var("Controlword", 0x6040, 0, UNSIGNED16, "rw", 0, pdo=True),
        var("Statusword", 0x6041, 0, UNSIGNED16, "ro", 0, pdo=True),
        var("Quick stop option code", 0x605A, 0, INTEGER16, "rw", 2),
        var("Modes of operation", 0x6060, 0, INTEGER8, "rw", 0, pdo=True),
        var("Modes of operation display", 0x6061, 0, INTEGER8, "ro", 0, pdo=True),
        var("Position actual value", 0x6064, 0, INTEGER32, "ro", 0, pdo=True),
        var("Velocity actual value", 0x606C, 0, INTEGER32, "ro", 0, pdo=True),
        var("Rated torque", 0x6076, 0, UNSIGNED32, "ro", rated_torque_mnm),
        var("Torque actual value", 0x6077, 0, INTEGER16, "ro", 0, pdo=True),
        var("Profile acceleration", 0x6083, 0, UNSIGNED32, "rw", 100000),
        var("Profile deceleration", 0x6084, 0, UNSIGNED32, "rw", 100000),
        var("Quick stop deceleration", 0x6085, 0, UNSIGNED32, "rw", 1000000),
        var("Target velocity", 0x60FF, 0, INTEGER32, "rw", 0, pdo=True),
    ):
        od.add_object(v)
    record(od, "Consumer heartbeat time", 0x1016, [
        var("Number of entries", 0x1016, 0, UNSIGNED8, "const", 1),
        var("Consumer heartbeat time 1", 0x1016, 1, UNSIGNED32, "rw", 0)], array=True)
    record(od, "Identity object", 0x1018, [
        var("Number of entries", 0x1018, 0, UNSIGNED8, "const", 4),
        var("Vendor-ID", 0x1018, 1, UNSIGNED32, "ro", 0),
        var("Product code", 0x1018, 2, UNSIGNED32, "ro", product_code),
        var("Revision number", 0x1018, 3, UNSIGNED32, "ro", 1),
        var("Serial number", 0x1018, 4, UNSIGNED32, "ro", node_id)])
    pdo_objects(od, node_id)
    return od


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, node_id, code, rated in (("hoist", 2, 0x4F01, 2000), ("topdrive", 3, 0x4F02, 10000)):
        od = drive_od(node_id, f"simrig emulated {name} drive (CiA 402, profile velocity)", code, rated)
        canopen.export_od(od, str(OUT / f"{name}.eds"), "eds")


if __name__ == "__main__":
    main()
