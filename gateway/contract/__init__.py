"""The rig's wire contract: the only part of :mod:`gateway` that ``controller`` and ``simrig`` import.

- :mod:`gateway.contract.codec` with ``rig.dbc`` — CAN frames (ids, signals, counter, CRC);
- :mod:`gateway.contract.rxcounter` — the receive counter that re-syncs after a forged jump;
- :mod:`gateway.contract.rigclock` — RIG_CLOCK ``time`` wraps modulo 2^32 ms; how to unwrap it;
- :mod:`gateway.contract.keys` — the Zenoh key scheme ``rig/<rig_id>/…``;
- :mod:`gateway.contract.payloads` — the msgpack payloads published and accepted on those keys;
- :mod:`gateway.contract.errors` — the error tree;
- :mod:`gateway.contract.cli_options` — the shared Zenoh / CAN / logging command-line options.

Nothing in this package opens a Zenoh session or a CAN bus (a test checks it).
"""
