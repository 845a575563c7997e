"""The Article 3 extended model: Detournay PDC bit-rock law with a qualitative dysfunction penalty.

Implements ``models.md`` §1 to the letter (the authors' reference implementation behind the
published Article 3 figures): the 12 1/4 in PDC bit, formations A ("hard", UCS 60 MPa) and B
("soft", UCS 50 MPa), three dysfunction zones per formation in the normalised WOB-RPM plane, a
smoothstep penalty on the depth of cut (never on torque), first-order actuators, an injected
torque step and formation switching by drilled depth.

Units: WOB in kg, RPM in rev/min, torque in N·m, ROP in m/h, MSE in MPa, depth in m, time in s.
Everything here is pure: no clock, no randomness; the caller passes ``dt_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

#: Gravitational acceleration used by the reference implementation, m/s².
G_M_S2 = 9.81
#: Bit radius of the 12 1/4 in PDC bit, mm.
BIT_RADIUS_MM = 12.25 * 25.4 / 2.0
#: Bit face area, mm².
BIT_AREA_MM2 = math.pi * BIT_RADIUS_MM**2


@dataclass(frozen=True)
class DetournayRock:
    """Detournay bit-rock interface law parameters (MPa, mm); derived quantities are properties."""

    ucs_mpa: float
    eta: float = 0.35  # intrinsic specific energy ratio: epsilon = UCS / eta
    zeta: float = 0.7  # cutting-face inclination ratio
    kappa: float = 5.0  # wear-flat contact factor
    friction: float = 0.3  # bit-rock friction coefficient mu
    gamma: float = 1.0  # bit geometry factor
    wear_flat_mm: float = 2.0  # wear-flat length l

    @property
    def epsilon_mpa(self) -> float:
        """Intrinsic specific energy, MPa."""
        return self.ucs_mpa / self.eta

    @property
    def e0_mpa(self) -> float:
        """Specific energy at the origin of the friction line, MPa."""
        return (1.0 - self.friction * self.gamma * self.zeta) * self.epsilon_mpa

    @property
    def s_star_mpa(self) -> float:
        """Drilling strength at the phase I/II transition, MPa."""
        return self.zeta * self.epsilon_mpa + self.kappa * self.ucs_mpa

    @property
    def e_star_mpa(self) -> float:
        """Specific energy at the phase I/II transition, MPa."""
        return self.epsilon_mpa + self.friction * self.gamma * self.ucs_mpa * self.kappa

    @property
    def w_star_n_mm(self) -> float:
        """Scaled WOB at the phase I/II transition, N/mm."""
        wf_star = self.ucs_mpa * self.wear_flat_mm
        return wf_star * (self.e_star_mpa - self.e0_mpa) / (self.e_star_mpa - self.epsilon_mpa)

    @property
    def d_star_mm(self) -> float:
        """Depth of cut per revolution at the transition, mm."""
        return self.w_star_n_mm / self.s_star_mpa

    @property
    def t_star_n_mm(self) -> float:
        """Scaled torque at the transition, N/mm."""
        return self.w_star_n_mm * self.e_star_mpa / self.s_star_mpa

    def depth_of_cut_mm(self, w_n_mm: float) -> float:
        """Depth of cut per revolution for scaled WOB ``w`` (phase I below w*, phase II above)."""
        if w_n_mm < self.w_star_n_mm:
            return w_n_mm / self.s_star_mpa
        return self.d_star_mm + (w_n_mm - self.w_star_n_mm) / (self.zeta * self.epsilon_mpa)

    def scaled_torque_n_mm(self, w_n_mm: float) -> float:
        """Scaled torque t for scaled WOB ``w``."""
        if w_n_mm < self.w_star_n_mm:
            return w_n_mm * self.e_star_mpa / self.s_star_mpa
        return self.t_star_n_mm + (w_n_mm - self.w_star_n_mm) / self.zeta

    def table2_constants(self, g_m_s2: float = G_M_S2) -> tuple[float, float, float, float]:
        """The thesis' Table 2 constants c1..c4 (WOB in kg, RPM, bit radius in m, ROP in m/h, T in N·m)."""
        to_m_h = 60.0 / 1000.0  # (mm/rev)·(rev/min) -> m/h
        c1 = g_m_s2 * to_m_h / 1000.0 / self.s_star_mpa
        c2 = g_m_s2 * to_m_h / 1000.0 / (self.zeta * self.epsilon_mpa)
        c3 = g_m_s2 * self.e_star_mpa / self.s_star_mpa / 2.0
        c4 = g_m_s2 / self.zeta / 2.0
        return c1, c2, c3, c4


class ZoneSide(Enum):
    """Which side of a zone's boundary line is dysfunctional."""

    ABOVE = "above"  # active when Wn > b + a·Rn
    BELOW = "below"  # active when Wn < b + a·Rn


@dataclass(frozen=True)
class DysfunctionZone:
    """A dysfunction region bounded by the line Wn = b + a·Rn in the normalised plane."""

    name: str
    slope_a: float
    offset_b: float
    weight_c: float
    side: ZoneSide

    def distance(self, wn: float, rn: float) -> float:
        """Penetration depth L into the zone, in the reference implementation's exact form (0 outside).

        Not the true perpendicular distance: Rn' is the foot of the perpendicular, but Wn' is the
        line's value at the *current* Rn. The published figures depend on this form.
        """
        line_wn = self.offset_b + self.slope_a * rn
        active = wn > line_wn if self.side is ZoneSide.ABOVE else wn < line_wn
        if not active:
            return 0.0
        a = self.slope_a
        rn_foot = (wn + rn / a - self.offset_b) / (a + 1.0 / a)
        return math.sqrt((wn - line_wn) ** 2 + (rn - rn_foot) ** 2)


def smoothstep(x: float) -> float:
    """0 for x <= 0, 3x² - 2x³ on (0, 1), 1 for x >= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return 3.0 * x * x - 2.0 * x * x * x


@dataclass(frozen=True)
class Formation:
    """A rock formation: Detournay law plus its dysfunction zones."""

    name: str
    rock: DetournayRock
    zones: tuple[DysfunctionZone, ...]

    #: WOB normalisation of the penalty plane, kg.
    WOB_NORM_KG = 20000.0
    #: RPM normalisation of the penalty plane, rev/min.
    RPM_NORM = 200.0

    def penalty(self, wob_kg: float, rpm: float) -> float:
        """Penalty R in [0, 1]: smoothstep of the weighted sum of zone distances."""
        wn = wob_kg / self.WOB_NORM_KG
        rn = rpm / self.RPM_NORM
        x = sum(z.weight_c * z.distance(wn, rn) for z in self.zones)
        return smoothstep(x)


def _zones(bw: tuple[float, float, float], fw: tuple[float, float, float], ss: tuple[float, float, float]) -> tuple[
    DysfunctionZone, ...
]:
    return (
        DysfunctionZone("backward whirl", *bw, side=ZoneSide.ABOVE),
        DysfunctionZone("forward whirl", *fw, side=ZoneSide.BELOW),
        DysfunctionZone("stick-slip", *ss, side=ZoneSide.ABOVE),
    )


#: Formation A ("hard", UCS 60 MPa); optimum ≈ 12,900 kg / 89.5 rpm.
FORMATION_A = Formation(
    "A", DetournayRock(ucs_mpa=60.0), _zones((-1.1, 1.135, 1.0), (0.5, -0.1, 1.0), (1.2, 0.1, 0.5))
)
#: Formation B ("soft", UCS 50 MPa); optimum ≈ 12,000 kg / 109 rpm.
FORMATION_B = Formation(
    "B", DetournayRock(ucs_mpa=50.0), _zones((-1.1, 1.2, 1.3), (0.5, -0.1, 1.3), (0.9, 0.1, 0.8))
)


@dataclass(frozen=True)
class BitResponse:
    """Static response of the extended model at one operating point."""

    rop_m_h: float
    torque_nm: float
    mse_mpa: float
    penalty: float


def bit_response(formation: Formation, wob_kg: float, rpm: float, extra_torque_nm: float = 0.0) -> BitResponse:
    """ROP, torque and MSE of the extended model; ``extra_torque_nm`` (a torque step) enters the MSE too.

    ROP and torque are 0 at WOB <= 0; MSE is then +inf (no rock is removed).
    """
    w_n_mm = wob_kg * G_M_S2 / BIT_RADIUS_MM
    rock = formation.rock
    penalty = formation.penalty(wob_kg, rpm)
    depth_mm = rock.depth_of_cut_mm(w_n_mm) * (1.0 - penalty)
    rop_m_h = depth_mm * rpm / 60.0 * 3.6
    torque_nm = rock.scaled_torque_n_mm(w_n_mm) * BIT_RADIUS_MM**2 / 2.0 / 1000.0 + extra_torque_nm
    omega_rad_s = rpm * 2.0 * math.pi / 60.0
    if rop_m_h > 0.0:
        mse = wob_kg * G_M_S2 / BIT_AREA_MM2 + torque_nm * omega_rad_s * 3600.0 / (rop_m_h * BIT_AREA_MM2)
    else:
        mse = math.inf
    return BitResponse(rop_m_h=rop_m_h, torque_nm=torque_nm, mse_mpa=mse, penalty=penalty)


@dataclass(frozen=True)
class FormationSwitch:
    """Load ``formation`` the first time the drilled depth exceeds ``depth_m``."""

    depth_m: float
    formation: Formation


@dataclass(frozen=True)
class TorqueStep:
    """Add ``torque_nm`` to the bit torque from step index ``from_step`` on (index counts from 1)."""

    from_step: int
    torque_nm: float


@dataclass
class ExtendedRigConfig:
    """Scenario of the dynamic extended plant."""

    formation: Formation = FORMATION_A
    switches: tuple[FormationSwitch, ...] = ()
    torque_step: TorqueStep | None = None
    tau_wob_s: float = 4.0
    tau_rpm_s: float = 3.0


@dataclass
class ExtendedRigState:
    """Plant state after a step: applied values, outputs and bookkeeping."""

    step_index: int = 0
    wob_kg: float = 0.0
    rpm: float = 0.0
    rop_m_h: float = 0.0
    torque_nm: float = 0.0
    mse_mpa: float = 0.0
    depth_m: float = 0.0
    formation: Formation = FORMATION_A
    fired_switches: set[int] = field(default_factory=set)


class ExtendedRig:
    """The extended model driven by first-order WOB/RPM actuators, one ``step`` per sample.

    Order inside a step (the reference procedure): formation switch on the depth reached by the
    previous step, torque step, actuators move toward the setpoints given (the previous step's
    commands), plant outputs, depth += ROP·dt. The rig starts at WOB = RPM = 0.
    """

    def __init__(self, config: ExtendedRigConfig | None = None) -> None:
        self.config = config or ExtendedRigConfig()
        self.state = ExtendedRigState(formation=self.config.formation)

    def reset(self) -> None:
        """Back to WOB = RPM = 0 at depth 0 in the initial formation."""
        self.state = ExtendedRigState(formation=self.config.formation)

    def step(self, wob_sp_kg: float, rpm_sp: float, dt_s: float = 1.0) -> ExtendedRigState:
        """Advance one sample under the held setpoints; returns the (mutable) state."""
        s = self.state
        cfg = self.config
        s.step_index += 1
        for k, sw in enumerate(cfg.switches):
            if k not in s.fired_switches and s.depth_m > sw.depth_m:
                s.fired_switches.add(k)
                s.formation = sw.formation
        extra_nm = 0.0
        if cfg.torque_step is not None and s.step_index >= cfg.torque_step.from_step:
            extra_nm = cfg.torque_step.torque_nm
        s.wob_kg += (wob_sp_kg - s.wob_kg) * dt_s / cfg.tau_wob_s
        s.rpm += (rpm_sp - s.rpm) * dt_s / cfg.tau_rpm_s
        out = bit_response(s.formation, s.wob_kg, s.rpm, extra_nm)
        s.rop_m_h, s.torque_nm, s.mse_mpa = out.rop_m_h, out.torque_nm, out.mse_mpa
        s.depth_m += out.rop_m_h / 3600.0 * dt_s
        return s
