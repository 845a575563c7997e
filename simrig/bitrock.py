"""Detournay-shaped bit-rock law of the Drillbotics lab rig (2.8 cm PDC bit in concrete).

The shape follows Detournay's cutting/frictional split as used in Article 2 (Fig. 5): phase I
is a line through the origin (inefficient, shallow depth of cut), phase II a steeper line
(efficient cutting) from the kink on. Founder (phase III) is *not* in the rock law: the thesis
emulates it with a separate simulation layer (:mod:`simrig.founder`).

The curve is defined at the reference speed (200 rpm, the drill-off tests of Fig. 5) in cm/min
per kg, because that is how the thesis reports it. Depth of cut per revolution depends on WOB
only, so ROP scales linearly with RPM. Torque is about proportional to WOB (7.2 N·m at 50 kg,
where the lab top drive stalls) plus a small friction term while rotating.

Numbers (``../shared/models.md`` §2, defaults a user can change):

* concrete A (UCS 25 MPa): 0.2 cm/min/kg in phase I, 0.5 cm/min/kg in phase II through
  7 cm/min at 28 kg and 13 cm/min at 40 kg (kink ≈ 23.3 kg).
* concrete B (UCS 35 MPa): weakly responsive phase I (2 cm/min at 28 kg), phase II from 34 kg
  through 4 cm/min at 42 kg.
"""

from __future__ import annotations

from dataclasses import dataclass

#: cm/min -> m/s.
CM_MIN_TO_M_S = 0.01 / 60.0
#: m/s -> cm/min.
M_S_TO_CM_MIN = 1.0 / CM_MIN_TO_M_S


@dataclass(frozen=True, slots=True)
class LabBitRock:
    """One concrete's ROP(WOB, RPM) and torque(WOB, RPM) for the lab bit.

    ROP below ``kink_wob_kg`` is ``phase1_cm_min_per_kg · WOB``; above it the phase II line with
    slope ``phase2_cm_min_per_kg`` continues from the kink. Both at ``ref_rpm``; other speeds
    scale ROP by ``rpm / ref_rpm`` (no cutting for rpm ≤ 0: a PDC bit does not cut backwards).
    """

    name: str
    ucs_mpa: float
    phase1_cm_min_per_kg: float
    kink_wob_kg: float
    phase2_cm_min_per_kg: float
    #: Bit torque per kg of WOB, N·m/kg (Detournay: torque ∝ WOB in both phases).
    torque_nm_per_kg: float = (7.2 - 0.2) / 50.0
    #: Friction torque of the rotating string (stabilizer, swivel), N·m.
    friction_nm: float = 0.2
    #: RPM at which the cm/min curve is defined (the drill-off tests of Fig. 5).
    ref_rpm: float = 200.0

    def rop_ref_cm_min(self, wob_kg: float) -> float:
        """ROP at the reference RPM in cm/min (0 for WOB ≤ 0)."""
        if wob_kg <= 0.0:
            return 0.0
        if wob_kg <= self.kink_wob_kg:
            return self.phase1_cm_min_per_kg * wob_kg
        return self.phase1_cm_min_per_kg * self.kink_wob_kg + self.phase2_cm_min_per_kg * (wob_kg - self.kink_wob_kg)

    def rop_cm_min(self, wob_kg: float, rpm: float) -> float:
        """ROP in cm/min at ``rpm`` (linear in RPM, 0 when not rotating forward)."""
        if rpm <= 0.0:
            return 0.0
        return self.rop_ref_cm_min(wob_kg) * (rpm / self.ref_rpm)

    def rop_m_s(self, wob_kg: float, rpm: float) -> float:
        """ROP in m/s at ``wob_kg`` and ``rpm``."""
        return self.rop_cm_min(wob_kg, rpm) * CM_MIN_TO_M_S

    def torque_nm(self, wob_kg: float, rpm: float) -> float:
        """Surface torque in N·m: bit torque ∝ WOB plus friction while rotating.

        Signed like ``rpm``. At rpm = 0 this is the torque the drive must overcome to start
        turning a loaded bit (no friction term yet: friction here is the rotating string's).
        """
        bit_nm = self.torque_nm_per_kg * max(wob_kg, 0.0)
        if rpm > 0.0:
            return bit_nm + self.friction_nm
        if rpm < 0.0:
            return -(bit_nm + self.friction_nm)
        return bit_nm

    def wob_for_rop_kg(self, rop_cm_min: float, rpm: float) -> float:
        """Inverse of :meth:`rop_cm_min` (the WOB that gives ``rop_cm_min`` at ``rpm``)."""
        if rpm <= 0.0 or rop_cm_min <= 0.0:
            return 0.0
        ref = rop_cm_min * self.ref_rpm / rpm
        kink_rop = self.phase1_cm_min_per_kg * self.kink_wob_kg
        if ref <= kink_rop:
            return ref / self.phase1_cm_min_per_kg
        return self.kink_wob_kg + (ref - kink_rop) / self.phase2_cm_min_per_kg


def _kink_a() -> float:
    # Phase I (0.2 cm/min/kg through the origin) meets the phase II line 7 + 0.5 (W - 28).
    return (7.0 - 0.5 * 28.0) / (0.2 - 0.5)


#: Concrete A (UCS 25 MPa): 3 cm/min at 15 kg, 7 cm/min at 28 kg, 13 cm/min at 40 kg.
CONCRETE_A = LabBitRock(
    name="A", ucs_mpa=25.0, phase1_cm_min_per_kg=0.2, kink_wob_kg=_kink_a(), phase2_cm_min_per_kg=0.5
)

#: Concrete B (UCS 35 MPa): 2 cm/min at 28 kg, phase II from 34 kg, 4 cm/min at 42 kg.
CONCRETE_B = LabBitRock(
    name="B",
    ucs_mpa=35.0,
    phase1_cm_min_per_kg=2.0 / 28.0,
    kink_wob_kg=34.0,
    phase2_cm_min_per_kg=(4.0 - 34.0 * 2.0 / 28.0) / (42.0 - 34.0),
)
