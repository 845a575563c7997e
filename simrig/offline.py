"""The lab rig run in-process at 50 Hz with the rig's own PID autodriller, for offline ES runs.

:class:`OfflineLabRig` wraps :class:`simrig.plant.LabRig` the way the Drillbotics rig's LabVIEW
program wrapped the real one (Article 2 §5.1): every 20 ms it reads the load cell, tares and
low-passes the WOB, runs a PI(D) autodriller that turns a WOB setpoint into a hoist velocity
setpoint, passes the RPM setpoint to the top drive and steps the plant. No bus, no Zenoh, no
clock: a 10-minute experiment runs in seconds.

The ROP estimate is not computed here: the caller feeds :attr:`LabSample.block_pos_m` (the
noisy guide-frame position) to its own estimator (the controller's Kalman filter), exactly as the
rig's control program did; the simulated founder layer (Eq. 17) acts in the plant, so the block
moves at the foundered rate and the estimate sees it.

The autodriller and the WOB filter are the gateway's own laws (:mod:`gateway.contract.laws`);
the gateway adds its WOB limit and torque back-off on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gateway.contract.errors import ConfigError
from gateway.contract.laws import LowPass, WobPiLaw
from gateway.contract.payloads import HoistMode
from simrig.bitrock import M_S_TO_CM_MIN
from simrig.plant import LabRig, LabRigConfig, LabRigState


@dataclass(frozen=True)
class LabAutodrillerConfig:
    """PI(D) gains and limits of the rig's autodriller (WOB error in kg -> hoist velocity in m/s)."""

    kp_m_s_per_kg: float = 1.0e-4
    ki_m_s2_per_kg: float = 4.0e-5
    kd_m_per_kg: float = 0.0
    max_down_m_s: float = 0.002
    max_up_m_s: float = 0.002


class LabAutodriller(WobPiLaw):
    """The rig's autodriller: the contract's WOB law with the lab gains (``step(...).output_m_s``)."""

    def __init__(self, config: LabAutodrillerConfig) -> None:
        super().__init__(config)
        self.config = config


@dataclass
class OfflineLabConfig:
    """The in-process lab rig: plant, control period, filters and autodriller."""

    rig: LabRigConfig = field(default_factory=LabRigConfig)
    autodriller: LabAutodrillerConfig = field(default_factory=LabAutodrillerConfig)
    #: Control and sensing period of the rig, s (50 Hz).
    dt_s: float = 0.02
    #: Low-pass time constant of the tared WOB the autodriller (and the seeker) use, s.
    wob_filter_tau_s: float = 0.2
    #: Samples averaged off bottom to tare the load cell.
    tare_samples: int = 25
    #: Flow rate while drilling, l/min (Article 2: 10 l/min).
    flow_lpm: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ConfigError(f'OfflineLabConfig "dt_s" must be > 0 s, but got {self.dt_s!r}')


@dataclass(frozen=True, slots=True)
class LabSample:
    """What the rig's control program sees after one 20 ms cycle (plus truth for plots)."""

    t_s: float
    wob_kg: float  # tared, low-passed load cell (what the autodriller regulates)
    wob_raw_kg: float  # tared load cell, unfiltered
    hookload_kg: float  # load cell (WOB + frame weight + noise)
    hoist_vel_m_s: float  # positive down
    torque_nm: float  # top-drive torque reading (noisy)
    rpm: float
    block_pos_m: float  # guide-frame encoder (noisy), positive down
    hole_depth_m: float
    wob_true_kg: float
    rop_true_cm_min: float  # actual bit ROP after the founder layer
    rop_raw_cm_min: float  # rock-law ROP before the founder layer
    layer: str
    on_bottom: bool
    target_depth: bool
    stall: bool
    upper_limit: bool
    lower_limit: bool


class OfflineLabRig:
    """Lab rig + autodriller at a fixed period: set the commands, call :meth:`step`."""

    def __init__(self, config: OfflineLabConfig | None = None, rng: np.random.Generator | int = 0) -> None:
        self.config = config or OfflineLabConfig()
        self.plant = LabRig(self.config.rig, rng)
        self.autodriller = LabAutodriller(self.config.autodriller)
        self.tare_kg = 0.0
        self._mode = HoistMode.VELOCITY
        self._velocity_m_s = 0.0
        self._wob_sp_kg = 0.0
        self.wob_filter = LowPass(self.config.wob_filter_tau_s)
        self.last: LabSample | None = None
        self._snapshot: LabRigState | None = None
        for enable in (self.plant.enable_hoist, self.plant.enable_topdrive, self.plant.enable_pump):
            enable(True)

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    def hold(self) -> None:
        """Stand still (velocity mode at 0)."""
        self.command_velocity(0.0)

    def command_velocity(self, velocity_m_s: float) -> None:
        """Velocity mode (tagging, lifting)."""
        self._mode = HoistMode.VELOCITY
        self._velocity_m_s = velocity_m_s

    def command_wob(self, wob_kg: float) -> None:
        """WOB mode through the autodriller (bumpless on the first switch)."""
        if self._mode is not HoistMode.WOB:
            self.autodriller.reset(self._velocity_m_s)
        self._mode = HoistMode.WOB
        self._wob_sp_kg = wob_kg

    def set_rpm(self, rpm: float) -> None:
        self.plant.set_rpm(rpm)

    def tare(self) -> float:
        """Hold still off bottom and average the hook load: the tare the WOB is measured against."""
        self.command_velocity(0.0)
        total = 0.0
        for _ in range(self.config.tare_samples):
            self.plant.step(self.config.dt_s)
            total += self.plant.state.hookload_kg
        self.tare_kg = total / self.config.tare_samples
        self._snapshot = None
        self.wob_filter.reset()
        return self.tare_kg

    def step(self) -> LabSample:
        """One control cycle: measure, filter, autodrill, advance the plant by ``dt_s``."""
        cfg = self.config
        dt = cfg.dt_s
        # The snapshot taken after the previous cycle is this cycle's measurement (same noise draw).
        before = self._snapshot if self._snapshot is not None else self.plant.state
        wob_raw = before.hookload_kg - self.tare_kg
        wob_filt = self.wob_filter.step(wob_raw, dt)
        if self._mode is HoistMode.WOB:
            self._velocity_m_s = self.autodriller.step(self._wob_sp_kg, wob_filt, dt).output_m_s
        self.plant.set_hoist_velocity(self._velocity_m_s)
        self.plant.set_flow(cfg.flow_lpm)
        self.plant.step(dt)
        s = self._snapshot = self.plant.state
        self.last = LabSample(
            t_s=s.t_s,
            wob_kg=wob_filt,
            wob_raw_kg=wob_raw,
            hookload_kg=s.hookload_kg,
            hoist_vel_m_s=s.hoist_vel_m_s,
            torque_nm=s.torque_nm,
            rpm=s.rpm,
            block_pos_m=s.block_pos_m,
            hole_depth_m=s.hole_depth_m,
            wob_true_kg=s.wob_kg,
            rop_true_cm_min=s.rop_m_s * M_S_TO_CM_MIN,
            rop_raw_cm_min=s.rop_raw_m_s * M_S_TO_CM_MIN,
            layer=s.layer,
            on_bottom=s.on_bottom,
            target_depth=s.target_depth,
            stall=s.stall,
            upper_limit=s.upper_limit,
            lower_limit=s.lower_limit,
        )
        return self.last
