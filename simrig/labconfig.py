"""Configuration and state snapshot of the simulated lab rig (used by :mod:`simrig.plant`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from gateway.contract.errors import ConfigError
from simrig.drive import DriveState, HoistFault, PumpState, TopdriveFault
from simrig.formations import FormationStack, concrete_a
from simrig.founder import THRESHOLD_CM_MIN, C, D


@dataclass
class LabRigConfig:
    """Geometry, drives, sensors and rock of the lab rig (defaults: Article 2's rig)."""

    #: Block position of the lower travel limit (upper limit is the 0 m datum), m.
    travel_m: float = 1.5
    #: Block position at which the bit tip touches the rock top with the string unloaded, m.
    rock_top_m: float = 0.85
    #: Block position at start, m (default: bit 5 cm above the rock).
    initial_block_pos_m: float = 0.80
    #: Depth of a pre-drilled pilot hole below the rock top, m (the thesis drilled 4-5 cm).
    pilot_depth_m: float = 0.0
    #: Axial stiffness of drill string + frame, kg of WOB per m of compression.
    stiffness_kg_m: float = 2.0e4
    #: Weight of guide frame and top drive seen by the load cell, kg.
    tare_kg: float = 30.0
    #: Load-cell noise, kg std per 50 Hz sample ("very noisy", Fig. 6).
    hookload_noise_kg: float = 3.0
    #: Encoder noise, m std.
    encoder_noise_m: float = 5e-6
    #: Torque-reading noise, N·m std (Fig. 7: "very noisy").
    torque_noise_nm: float = 0.3
    #: RPM-reading noise, rpm std.
    rpm_noise: float = 0.5
    #: Flow-reading noise, l/min std.
    flow_noise_lpm: float = 0.05
    #: Hoist velocity-loop time constant, s.
    hoist_tau_s: float = 0.05
    #: Hoist speed limit, m/s (the DBC setpoint range).
    hoist_max_m_s: float = 0.06
    #: WOB above which the hoist latches an overload fault while pushing down, kg.
    overload_kg: float = 120.0
    #: Hook load above which the load cell reports overload, kg.
    loadcell_max_kg: float = 200.0
    #: Top-drive RPM-loop time constant, s.
    topdrive_tau_s: float = 0.3
    #: Top-drive acceleration limit, rpm/s.
    topdrive_accel_rpm_s: float = 600.0
    #: Ramp-down rate when disabled or after a command timeout, rpm/s.
    topdrive_ramp_down_rpm_s: float = 400.0
    #: Deceleration on e-stop, rpm/s.
    estop_decel_rpm_s: float = 5000.0
    #: Time constant of the RPM collapse in a stall, s.
    stall_collapse_tau_s: float = 0.05
    #: Largest RPM setpoint the top drive accepts (larger ones are clamped, fault bit limit).
    max_rpm: float = 1000.0
    #: Continuous torque above which the top drive stalls, N·m.
    stall_torque_nm: float = 7.2
    #: How long the torque must stay above the stall torque, s.
    stall_time_s: float = 0.2
    #: Pump flow-loop time constant, s.
    pump_tau_s: float = 0.5
    #: Standpipe pressure per (l/min)², bar (2 bar at 10 l/min).
    pressure_bar_per_lpm2: float = 0.02
    #: Rock sample below the rock top.
    formation: FormationStack = field(default_factory=concrete_a)
    #: Eq. 17 threshold, cm/min, and coefficients.
    founder_threshold_cm_min: float = THRESHOLD_CM_MIN
    founder_c: float = C
    founder_d: float = D

    def __post_init__(self) -> None:
        for name in ("travel_m", "stiffness_kg_m", "hoist_tau_s", "topdrive_tau_s", "hoist_max_m_s",
                     "stall_torque_nm", "pump_tau_s", "stall_collapse_tau_s"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f'LabRigConfig "{name}" must be > 0, got {getattr(self, name)}')
        if not 0.0 <= self.initial_block_pos_m <= self.travel_m:
            raise ConfigError(
                f'LabRigConfig "initial_block_pos_m" must be in [0, {self.travel_m}], got {self.initial_block_pos_m}'
            )
        if not 0.0 <= self.pilot_depth_m < self.formation.height_m:
            raise ConfigError(f'LabRigConfig "pilot_depth_m" must be in [0, rock height), got {self.pilot_depth_m}')


@dataclass(slots=True)
class LabRigState:
    """Snapshot of the rig after a step. ``*_true_*`` and ``wob_kg`` are noise-free.

    A fresh copy per read: changing it changes nothing in the rig. (Not ``frozen``: a frozen
    dataclass of this size costs several µs more per step in a 50 Hz loop.)
    """

    t_s: float
    block_pos_m: float  # encoder reading (noisy)
    block_pos_true_m: float
    bit_depth_m: float  # bit tip below the rock top (negative above it)
    hole_depth_m: float
    hoist_vel_m_s: float
    wob_kg: float
    hookload_kg: float  # load-cell reading: WOB + tare + noise
    rpm: float  # encoder reading (noisy)
    rpm_true: float
    torque_nm: float  # top-drive reading (noisy)
    torque_true_nm: float
    flow_lpm: float
    pressure_bar: float
    rop_m_s: float  # actual bit ROP after the founder layer
    rop_raw_m_s: float  # rock-law ROP before the founder layer
    on_bottom: bool
    target_depth: bool
    upper_limit: bool
    lower_limit: bool
    stall: bool
    overload: bool  # load cell over range
    estop: bool  # e-stop input pressed
    hoist_state: DriveState
    topdrive_state: DriveState
    pump_state: PumpState
    hoist_fault: HoistFault
    topdrive_fault: TopdriveFault
    layer: str  # rock at the hole bottom ("" below the sample)
