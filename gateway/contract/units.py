"""Unit conversions shared by the gateway, the controller and the simulator (one definition each)."""

from __future__ import annotations

#: cm/min per m/h: ROP is published in m/h (``rop_m_h``); the lab tunes ``mu`` and reports ROP in
#: cm/min (Article 2). 1 m/h = 100 cm / 60 min.
CM_MIN_PER_M_H = 100.0 / 60.0
