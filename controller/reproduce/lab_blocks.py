"""Rock blocks of the Article 2 reproductions: Experiment 4's concrete B and the plants' brute-force J-optimum."""

from __future__ import annotations

import math
from dataclasses import dataclass

from simrig.bitrock import CONCRETE_A, CONCRETE_B, LabBitRock
from simrig.formations import FormationStack, Layer, concrete_a
from simrig.founder import founder_rop


@dataclass(frozen=True, slots=True)
class AnchoredPhaseOneRock(LabBitRock):
    """A :class:`LabBitRock` whose phase I line passes through ``(anchor_wob_kg, anchor_cm_min)``, not the origin.

    Needed for Experiment 4: the text's concrete B drills ~2 cm/min at 28 kg yet rewards more
    WOB with J = ROP - 0.1*WOB; a phase I through the origin has slope 2/28 < mu there, so any
    gradient seeker would (correctly) back off. models.md §2 lists this inconsistency.
    """

    anchor_wob_kg: float = 28.0
    anchor_cm_min: float = 2.0

    def rop_ref_cm_min(self, wob_kg: float) -> float:
        if wob_kg <= 0.0:
            return 0.0
        kink_rop = self.anchor_cm_min + self.phase1_cm_min_per_kg * (self.kink_wob_kg - self.anchor_wob_kg)
        if wob_kg <= self.kink_wob_kg:
            return max(0.0, self.anchor_cm_min + self.phase1_cm_min_per_kg * (wob_kg - self.anchor_wob_kg))
        return kink_rop + self.phase2_cm_min_per_kg * (wob_kg - self.kink_wob_kg)


#: Concrete B of Experiment 4: 2 cm/min at 28 kg, weakly responsive phase I (0.12 cm/min/kg, just above
#: mu = 0.1) up to 31 kg, phase II 0.2 cm/min/kg (4.6 cm/min at 42 kg; the text: ~4). Torque as models.md's B.
EXP4_CONCRETE_B = AnchoredPhaseOneRock(
    name="B", ucs_mpa=35.0, phase1_cm_min_per_kg=0.12, kink_wob_kg=31.0, phase2_cm_min_per_kg=0.2,
    torque_nm_per_kg=CONCRETE_B.torque_nm_per_kg, friction_nm=CONCRETE_B.friction_nm,
)  # fmt: skip


def stack(name: str) -> FormationStack:
    """The block of an experiment: "A" (concrete A) or "AB" (20 cm of A over 40 cm of Experiment 4's B)."""
    if name == "AB":  # 20 cm of A over 40 cm of B, founder layer on as in every experiment
        return FormationStack("AB", (Layer(CONCRETE_A, 0.2, founder=True), Layer(EXP4_CONCRETE_B, 0.4, founder=True)))
    return concrete_a()


def lab_j_optimum_kg(rock: LabBitRock = CONCRETE_A, mu: float = 0.1, rpm: float = 200.0, founder: bool = True) -> float:
    """Brute-force WOB maximising ``J = ROP_sim - mu*WOB`` (cm/min) on a 0.01 kg grid, 0-50 kg."""
    best_w, best_j = 0.0, -math.inf
    for k in range(5001):
        w = k * 0.01
        rop = rock.rop_cm_min(w, rpm)
        j = (founder_rop(rop) if founder else rop) - mu * w
        if j > best_j:
            best_w, best_j = w, j
    return best_w
