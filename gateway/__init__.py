"""rigbus gateway: the rig's single door between Zenoh and CAN, and the loops that keep it safe.

Contract modules (importable by controller and simrig): :mod:`gateway.codec` (with
``rig.dbc``), :mod:`gateway.keys`, :mod:`gateway.payload`, :mod:`gateway.errors`,
:mod:`gateway.zenoh_args`. Everything else here is gateway I/O.
"""

__version__ = "0.1.0"
