"""Drive profiles: how the gateway talks to its hoist and top drive (``[drives] profile``).

A plain registry, like python-can's ``BACKENDS``: name -> (module, class), imported on first use
so the base install does not need ``canopen`` (``pip install rigbus[cia402]``).

* ``rigbus`` (:mod:`gateway.drives.rigbus`): HOIST_CMD / TOPDRIVE_CMD and their status frames of rig.dbc.
* ``cia402`` (:mod:`gateway.drives.cia402`): two CANopen CiA 402 drives in profile velocity mode.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from gateway.contract.codec import RigCodec, TxCounter
from gateway.contract.errors import ConfigError
from gateway.drives.base import DriveProfile, SendFrame

if TYPE_CHECKING:
    from gateway.config import GatewayConfig

#: Profile name -> (module, class).
PROFILES: dict[str, tuple[str, str]] = {
    "rigbus": ("gateway.drives.rigbus", "RigbusProfile"),
    "cia402": ("gateway.drives.cia402", "Cia402Profile"),
}

__all__ = ["PROFILES", "DriveProfile", "make_profile"]


def make_profile(cfg: GatewayConfig, codec: RigCodec, tx: TxCounter, send: SendFrame) -> DriveProfile:
    """The profile ``cfg.drives.profile`` names."""
    name = cfg.drives.profile
    try:
        module_name, class_name = PROFILES[name]
    except KeyError:
        raise ConfigError(f"unknown drive profile {name!r} (known: {', '.join(PROFILES)})") from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ConfigError(f"drive profile {name!r} needs {e.name}: pip install 'rigbus[{name}]'") from e
    cls: type[DriveProfile] = getattr(module, class_name)
    return cls(cfg, codec, tx, send)
