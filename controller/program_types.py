"""Value types of the drilling program: phases, parameters, commands, status, the seeker protocol.

Kept apart from the state machine (:mod:`controller.program`) so configuration code and the loop
can use them without the machine; :mod:`controller.program` re-exports every name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

from controller.sample import Sample, SeekerState, Setpoint
from gateway.contract.payloads import HoistMode


class Phase(Enum):
    """States of the drilling program."""

    WAIT_START = "wait_start"  # nothing moves until an operator's cmd/program start
    WAIT_GATEWAY = "wait_gateway"
    TARE = "tare"
    TAG_BOTTOM = "tag_bottom"
    RAMP_RPM = "ramp_rpm"
    RAMP_WOB = "ramp_wob"
    EXCITE = "excite"
    OPTIMIZE = "optimize"
    PULL_OFF = "pull_off"
    STOP_ROTATION = "stop_rotation"
    DONE = "done"
    HALTED = "halted"


#: Phases in which the bit may be on bottom and drilling.
DRILLING_PHASES = frozenset({Phase.RAMP_RPM, Phase.RAMP_WOB, Phase.EXCITE, Phase.OPTIMIZE})
#: Phases in which the program does not command the rig at all.
SILENT_PHASES = frozenset({Phase.WAIT_START, Phase.WAIT_GATEWAY, Phase.HALTED})


@dataclass
class ProgramConfig:
    """Drilling-program parameters (rig time, SI units plus kg and rpm)."""

    #: Filtered WOB rise over the off-bottom level that counts as "tagged", kg (well above the
    #: filtered noise).
    tag_wob_kg: float = 4.0
    #: The approach holds this much more than the tag WOB (WOB mode), kg.
    tag_margin_kg: float = 2.0
    #: None (default): approach in WOB mode (the gateway's autodriller lowers at its max_down
    #: speed and holds a light WOB on contact by itself). A speed in m/s: approach in velocity
    #: mode at that speed (faster, but a stalled controller keeps lowering until the gateway
    #: watchdog fires).
    tag_speed_m_s: float | None = None
    #: Standing still at the start of tagging, over which the off-bottom WOB level is averaged, s.
    tag_baseline_s: float = 1.0
    #: WOB held while ramping RPM on bottom, kg.
    ramp_rpm_wob_kg: float = 2.0
    #: RPM ramp rate, rpm/s.
    rpm_ramp_rpm_s: float = 40.0
    #: Measured RPM within this of the target ends the RPM ramp, rpm.
    rpm_tolerance_rpm: float = 5.0
    #: WOB setpoint ramp rate towards WOB0, kg/s.
    wob_ramp_kg_s: float = 0.5
    #: Constant-WOB drilling after the ramp, before the excitation period, s.
    settle_s: float = 10.0
    #: Target depth below the first tag point, m; None: only the rig's target_depth flag stops.
    target_depth_m: float | None = 0.5
    #: Lifting speed for tare and pull-off, m/s (magnitude; lifting is negative velocity).
    lift_speed_m_s: float = 0.01
    #: Distance lifted above the point where the bit left bottom, m.
    pull_off_clearance_m: float = 0.02
    #: Lift at most this far to get off bottom before taring, m.
    tare_max_lift_m: float = 0.05
    #: Stand still this long before taring, s.
    tare_settle_s: float = 1.0
    #: Give up waiting for a tare reply after this long, s (then retry).
    tare_timeout_s: float = 5.0
    #: Tare attempts before halting.
    tare_attempts: int = 3
    #: Tare again when resuming after a halt (default: only the first start tares).
    retare_on_resume: bool = False
    #: Measured |RPM| below this counts as stopped, rpm.
    stopped_rpm: float = 2.0
    #: ... for this long, s.
    stopped_confirm_s: float = 0.5
    #: Use the gateway's filtered WOB (``wob_filt_kg``) for the seeker instead of the raw one.
    use_filtered_wob: bool = True
    #: Kalman filter (ROP from block position): process noise on ROP, m/s^2.
    rop_process_noise_m_s2: float = 2e-4
    #: Kalman filter: block position measurement noise, m.
    rop_position_noise_m: float = 2e-4
    #: Give the seeker the ROP through the thesis' software founder layer (Article 2 Eq. 17,
    #: controller.founder_layer): the rig drills at the raw ROP, only the optimiser sees the reduced one.
    founder_layer: bool = False
    #: Bit diameter for MSE, in (lab PDC bit: 2.8 cm).
    bit_diameter_in: float = 2.8 / 2.54


@dataclass(frozen=True)
class Commands:
    """What the program wants sent this cycle. ``active=False``: send nothing."""

    active: bool
    hoist_mode: HoistMode = HoistMode.HOLD
    wob_kg: float | None = None
    velocity_m_s: float | None = None
    rpm: float = 0.0
    #: The loop should query ``rig/<id>/tare`` now (once per request).
    tare: bool = False


SILENT = Commands(active=False)


@dataclass
class ProgramStatus:
    """A snapshot for ``state/controller``."""

    t: float = 0.0
    phase: Phase = Phase.WAIT_START
    reason: str = "waiting for cmd/program start"
    wob0_kg: float = 0.0
    rpm0: float = 0.0
    wob_sp_kg: float = 0.0
    rpm_sp: float = 0.0
    rop_m_h: float = 0.0
    mse_mpa: float = 0.0
    wob_kg: float = 0.0  # last measurement: filtered WOB, kg
    rpm: float = 0.0  # last measurement: RPM
    torque_nm: float = 0.0  # last measurement: torque, N.m
    depth_m: float = 0.0  # block below the first tag point now, m
    max_depth_m: float = 0.0  # deepest block position below the tag point so far, m
    tag_pos_m: float | None = None
    seeker: SeekerState = field(default_factory=SeekerState)
    halts: int = 0


class Seeker(Protocol):
    """What the program needs of an extremum seeker (:class:`controller.es.WobSeeker`, ``WobRpmSeeker``)."""

    def observe(self, sample: Sample, dt: float) -> None: ...

    def step(self, sample: Sample, dt: float) -> Setpoint: ...

    @property
    def state(self) -> SeekerState: ...


#: ``factory(wob0_kg, rpm0) -> Seeker``.
SeekerFactory = Callable[[float, float], Seeker]
