"""rigbus gateway: the rig's single door between Zenoh and CAN, and the loops that keep it safe.

:mod:`gateway.contract` is the wire contract (DBC, codec, keys, payloads, errors, shared CLI
options): the only part of the gateway that ``controller`` and ``simrig`` may import. Everything
else here is the gateway's runtime.
"""

__version__ = "0.1.0"
