"""CiA 402 pieces without a bus: the 402 state machine tables, [drives] config and units, COB-IDs
beside rig.dbc, the shipped EDS files."""

from __future__ import annotations

from pathlib import Path

import canopen
import pytest

from gateway.config import config_from_dict
from gateway.contract import cobid
from gateway.contract.codec import RigCodec
from gateway.contract.errors import ConfigError
from gateway.contract.p402 import (
    DISABLE_VOLTAGE,
    ENABLE_OPERATION,
    FAULT_RESET,
    QUICK_STOP,
    SHUTDOWN,
    STATUSWORD,
    SWITCH_ON,
    State402,
    controlword,
    decode_statusword,
    next_state,
)
from gateway.drives.cia402_boot import RPDO_MAP, TPDO_MAP
from gateway.drives.config import DrivesConfig, HoistDriveConfig, TopdriveDriveConfig
from simrig import cia402_rig


@pytest.mark.parametrize("state", list(State402))
def test_every_state_round_trips_through_its_statusword(state: State402) -> None:
    assert decode_statusword(STATUSWORD[state]) is state
    assert decode_statusword(STATUSWORD[state] | 0x0C80) is state  # warning / target reached / limit bits


@pytest.mark.parametrize("word, state", [
    (0x0000, State402.NOT_READY_TO_SWITCH_ON), (0x0250, State402.SWITCH_ON_DISABLED),
    (0x0021, State402.READY_TO_SWITCH_ON), (0x0023, State402.SWITCHED_ON), (0x1637, State402.OPERATION_ENABLED),
    (0x0007, State402.QUICK_STOP_ACTIVE), (0x000F, State402.FAULT_REACTION_ACTIVE), (0x0008, State402.FAULT)])
def test_statusword_decoding_follows_the_cia402_masks(word: int, state: State402) -> None:
    assert decode_statusword(word) is state


def test_master_walks_a_slave_to_operation_enabled_and_quick_stops_it() -> None:
    state = State402.SWITCH_ON_DISABLED
    words = []
    for _ in range(5):
        word = controlword(state, enable=True, reset=False)
        words.append(word)
        state = next_state(state, word, fault=False)
    assert words[:3] == [SHUTDOWN, SWITCH_ON, ENABLE_OPERATION] and state is State402.OPERATION_ENABLED
    assert controlword(state, enable=False, reset=False) == QUICK_STOP
    assert next_state(state, QUICK_STOP, fault=False) is State402.QUICK_STOP_ACTIVE


def test_fault_reset_only_when_asked() -> None:
    assert controlword(State402.FAULT, enable=True, reset=False) == DISABLE_VOLTAGE  # never a blind reset
    assert controlword(State402.FAULT, enable=True, reset=True) == FAULT_RESET
    assert next_state(State402.FAULT, FAULT_RESET, fault=False) is State402.SWITCH_ON_DISABLED
    assert next_state(State402.FAULT, FAULT_RESET, fault=True) is State402.FAULT  # cause still there


def test_drive_units_round_trip_and_defaults_match_the_emulated_drives() -> None:
    h, td = HoistDriveConfig(), TopdriveDriveConfig()
    assert h.units_to_m_s(h.m_s_to_units(0.0003)) == pytest.approx(0.0003, rel=1e-3)
    assert h.m_s_to_units(0.02) == 24000  # 0.02 m/s / 5 mm lead * 10 gear = 2400 motor rpm, 0.1 rpm units
    assert h.units_to_m(4096 * 10 * 20) == pytest.approx(0.1)  # 20 screw turns of 5 mm
    assert td.units_to_rpm(td.rpm_to_units(200.0)) == 200.0 and td.permille_to_nm(450) == pytest.approx(4.5)
    assert (h.lead_m, h.gear_ratio, h.position_units_per_rev, h.velocity_units_per_rpm, h.rated_torque_nm) == (
        cia402_rig.HOIST_LEAD_M, cia402_rig.HOIST_GEAR, cia402_rig.POSITION_UNITS_PER_REV,
        cia402_rig.VELOCITY_UNITS_PER_RPM, cia402_rig.HOIST_RATED_TORQUE_NM)
    assert (td.node_id, h.node_id) == (cia402_rig.TOPDRIVE_NODE_ID, cia402_rig.HOIST_NODE_ID)
    assert td.rated_torque_nm == cia402_rig.TOPDRIVE_RATED_TORQUE_NM and td.gear_ratio == cia402_rig.TOPDRIVE_GEAR


@pytest.mark.parametrize("table, fragment", [
    ({"profile": "ethercat"}, "drives.profile must be one of"),
    ({"hoist": {"node_id": 1}}, "must differ"),
    ({"hoist": {"node_id": 2.5}}, "drives.hoist.node_id must be a positive integer"),
    ({"hoist": {"lead_m": -1.0}}, "drives.hoist.lead_m must be > 0"),
    ({"hoist": {"polarity": 0.5}}, "polarity must be 1 or -1"),
    ({"cia402": {"abort_connection_option": 7}}, "0x6007"),
    ({"topdrive": {"torque": 1.0}}, "unknown key(s) in [drives.topdrive]"),
    ({"cia402": {"node_id": 200}}, "unknown key(s) in [drives.cia402]"),
    ({"hoist": {"node_id": 128}}, "1..127"),
])
def test_drives_config_is_strict(table: dict, fragment: str) -> None:
    with pytest.raises(ConfigError) as e:
        config_from_dict({"drives": table})
    assert fragment in str(e.value)


def test_drives_config_from_toml_table() -> None:
    cfg = config_from_dict({"drives": {"profile": "cia402", "hoist": {"node_id": 5}, "cia402": {"boot_retries": 1}}})
    assert cfg.drives == DrivesConfig(profile="cia402", hoist=HoistDriveConfig(node_id=5),
                                      cia402=cfg.drives.cia402) and cfg.drives.cia402.boot_retries == 1
    assert cfg.as_dict()["drives"]["hoist"]["node_id"] == 5


def test_canopen_cob_ids_do_not_collide_with_rig_dbc() -> None:
    dbc_ids = [m.frame_id for m in RigCodec().database.messages]
    d = DrivesConfig()
    assert cobid.collisions([d.hoist.node_id, d.topdrive.node_id, d.cia402.gateway_node_id], dbc_ids) == []
    assert cobid.SYNC in dbc_ids  # RIG_CLOCK sits on SYNC: the profile never uses SYNC (documented)
    assert cobid.collisions([0x10], dbc_ids) == ["node 16 RPDO1 0x210"]  # the check does find a real collision


@pytest.mark.parametrize("name", ["hoist", "topdrive"])
def test_shipped_eds_holds_every_object_the_gateway_uses(name: str) -> None:
    od = canopen.import_od(str(cia402_rig.eds_path(name)))
    written = {0x1000, 0x1016, 0x1017, 0x6007, 0x605A, 0x6060, 0x6061, 0x6076, 0x1400, 0x1600, 0x1800, 0x1801,
               0x1A00, 0x1A01}
    mapped = {i for *_, entries in RPDO_MAP + TPDO_MAP for i, _, _ in entries}
    for index in written | mapped:
        assert index in od, f"0x{index:04X} missing from {name}.eds"
    for index in mapped:
        assert od[index].pdo_mappable, f"0x{index:04X} not PDO-mappable in {name}.eds"
    assert od[0x1000].default & 0xFFFF == 402


def test_gateway_run_drives_flag_overrides_the_config_profile(tmp_path: Path) -> None:
    from gateway.cli import build_parser, gateway_config

    path = tmp_path / "gw.toml"
    path.write_text('[drives]\nprofile = "rigbus"\n[drives.hoist]\nnode_id = 5\n')
    args = build_parser().parse_args(["run", "-i", "virtual", "-c", "x", "--config", str(path), "--drives", "cia402"])
    cfg = gateway_config(args)
    assert cfg.drives.profile == "cia402" and cfg.drives.hoist.node_id == 5  # the rest of [drives] is kept
    args = build_parser().parse_args(["run", "-i", "virtual", "-c", "x", "--config", str(path)])
    assert gateway_config(args).drives.profile == "rigbus"


def test_simrig_cli_offers_the_drive_profiles() -> None:
    from simrig.cli import build_parser

    ns = build_parser().parse_args(["run", "--drives", "cia402", "--serve-can", "127.0.0.1:0"])
    assert ns.drives == "cia402"
    ns = build_parser().parse_args(["bench", "--drives", "cia402"])
    assert ns.drives == "cia402"
