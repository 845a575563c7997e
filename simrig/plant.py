"""The Drillbotics lab rig as a pure fixed-step plant: hoist, string, bit-rock, top drive, pump.

No I/O, no wall clock: :meth:`LabRig.step` advances rig time by ``dt_s`` using the inputs set
through the ``set_*`` / ``enable_*`` methods; noise comes from an injected seeded
``numpy.random.Generator``. One step is plain float arithmetic (no arrays), so the plant runs
thousands of times faster than real time at 50 Hz.

Model (positions in m from the hoist's upper travel limit, positive downward, as rig.dbc):

* hoist: ball screw with a first-order velocity loop (``hoist_tau_s``), quick stop when not
  enabled, hard travel limits at 0 and ``travel_m`` (motion into an active limit is refused).
* string: an axial spring. With the bit on bottom, WOB = k · (block − bit) ≥ 0 so
  dWOB/dt = k · (v_block − ROP); off bottom the bit moves with the block.
* bit: advances at ROP(WOB, RPM) of the layer it is in, after the founder layer (Eq. 17) when
  that layer has it on; the hole deepens by exactly what the bit drilled.
* load cell: hook load = WOB + tare + Gaussian noise; encoder: position + noise.
* top drive: RPM loop (first order, acceleration limited); torque from the bit plus friction;
  a continuous torque above ``stall_torque_nm`` for ``stall_time_s`` stalls it: RPM collapses
  and the stall fault latches until reset.
* target depth once the hole reaches the bottom of the rock sample (the bit breaks through).
"""

from __future__ import annotations

import math

import numpy as np

from gateway.contract.errors import ConfigError
from simrig.drive import (
    HOIST_FAULT_BY_VALUE,
    TOPDRIVE_FAULT_BY_VALUE,
    DriveState,
    HoistFault,
    PumpState,
    TopdriveFault,
    resolve_state,
)
from simrig.founder import founder_rop_m_s
from simrig.labconfig import LabRigConfig, LabRigState

__all__ = ["LabRig", "LabRigConfig", "LabRigState"]


def _finite(what: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{what} must be finite, got {value}")  # NaN would poison the state for good
    return value


class LabRig:
    """The lab rig plant. Set inputs, call :meth:`step`, read :attr:`state`."""

    #: Standard normals drawn from the RNG at a time (drawing scalars one by one is slow).
    NOISE_BLOCK = 8192

    def __init__(self, config: LabRigConfig | None = None, rng: np.random.Generator | int = 0) -> None:
        self.config = cfg = config if config is not None else LabRigConfig()
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._noise: list[float] = []
        self._ni = 0
        self._k = cfg.stiffness_kg_m
        self._stack = cfg.formation
        self._height = cfg.formation.height_m
        self._dt_cache = -1.0
        # inputs
        self._v_sp = 0.0
        self._rpm_sp = 0.0
        self._flow_sp = 0.0
        self._hoist_enable = False
        self._td_enable = False
        self._pump_enable = False
        self._estop_pressed = False
        # state
        self.t_s = 0.0
        self._pos = cfg.initial_block_pos_m
        self._v = 0.0
        self._hole = cfg.pilot_depth_m
        self._through = False
        self._wob = 0.0
        self._rop = 0.0
        self._rop_raw = 0.0
        self._rpm = 0.0
        self._torque = 0.0
        self._flow = 0.0
        self._stall_timer = 0.0
        self._hoist_latched = 0
        self._td_latched = 0
        self._hoist_estop = False
        self._td_estop = False
        self._td_quick = False
        self._td_live = 0
        self._upper = self._pos <= 0.0
        self._lower = self._pos >= cfg.travel_m
        self._n = (0.0, 0.0, 0.0, 0.0, 0.0)
        self._update_contact()

    # --- inputs ------------------------------------------------------------------------------
    def set_hoist_velocity(self, m_s: float) -> None:
        """Hoist velocity setpoint, m/s, positive down (clamped to ``hoist_max_m_s``)."""
        self._v_sp = _finite("hoist velocity setpoint", m_s)

    def set_rpm(self, rpm: float) -> None:
        """Top-drive speed setpoint, rpm."""
        self._rpm_sp = _finite("rpm setpoint", rpm)

    def set_flow(self, lpm: float) -> None:
        """Pump flow setpoint, l/min."""
        self._flow_sp = max(_finite("flow setpoint", lpm), 0.0)

    def enable_hoist(self, enabled: bool) -> None:
        self._hoist_enable = bool(enabled)

    def enable_topdrive(self, enabled: bool) -> None:
        self._td_enable = bool(enabled)

    def quick_stop_topdrive(self, active: bool) -> None:
        """A disabled top drive stops at the e-stop deceleration instead of ramping (CiA 402 quick stop)."""
        self._td_quick = bool(active)

    def enable_pump(self, enabled: bool) -> None:
        self._pump_enable = bool(enabled)

    def set_estop(self, pressed: bool) -> None:
        """The rig's e-stop input. Pressing latches ESTOP in both drives until release + reset."""
        self._estop_pressed = bool(pressed)
        if pressed:
            self._hoist_estop = self._td_estop = True

    def trip_comm_timeout(self, hoist: bool = False, topdrive: bool = False) -> None:
        """Latch the comm_timeout fault (the drive's master went silent)."""
        if hoist:
            self._hoist_latched |= HoistFault.COMM_TIMEOUT
        if topdrive:
            self._td_latched |= TopdriveFault.COMM_TIMEOUT

    def trip_drive_fault(self, hoist: bool = False, topdrive: bool = False) -> None:
        """Latch the drive_fault bit (the drive itself failed; state FAULT until a reset)."""
        if hoist:
            self._hoist_latched |= HoistFault.DRIVE_FAULT
        if topdrive:
            self._td_latched |= TopdriveFault.DRIVE_FAULT

    def reset_hoist(self) -> None:
        """Clear the hoist's latched faults, and its e-stop latch if the e-stop is released."""
        self._hoist_latched = 0
        if not self._estop_pressed:
            self._hoist_estop = False

    def reset_topdrive(self) -> None:
        """Clear the top drive's latched faults (stall too), and its e-stop latch if released."""
        self._td_latched = 0
        self._stall_timer = 0.0
        if not self._estop_pressed:
            self._td_estop = False

    def reset_faults(self) -> None:
        """Reset both drives."""
        self.reset_hoist()
        self.reset_topdrive()

    # --- physics -----------------------------------------------------------------------------
    def _draw(self) -> None:
        i = self._ni
        buf = self._noise
        if i + 5 > len(buf):
            self._noise = buf = self._rng.standard_normal(self.NOISE_BLOCK).tolist()
            i = 0
        self._n = (buf[i], buf[i + 1], buf[i + 2], buf[i + 3], buf[i + 4])
        self._ni = i + 5

    def _coeffs(self, dt_s: float) -> None:
        cfg = self.config
        self._dt_cache = dt_s
        self._a_hoist = 1.0 - math.exp(-dt_s / cfg.hoist_tau_s)
        self._a_td = 1.0 - math.exp(-dt_s / cfg.topdrive_tau_s)
        self._a_pump = 1.0 - math.exp(-dt_s / cfg.pump_tau_s)
        self._k_collapse = math.exp(-dt_s / cfg.stall_collapse_tau_s)

    def step(self, dt_s: float) -> None:
        """Advance the rig by ``dt_s`` seconds."""
        if dt_s != self._dt_cache:
            if not dt_s > 0.0:
                raise ConfigError(f"dt_s must be > 0, got {dt_s}")
            self._coeffs(dt_s)
        cfg = self.config
        # Top drive and bit act on the WOB at the start of the step, then the block moves: at a
        # steady state the reported WOB is exactly the one that drills at the block's speed.
        self._step_topdrive(dt_s, cfg)
        self._drill(dt_s)
        self._step_hoist(dt_s, cfg)
        self._update_contact()
        # pump: no latched faults; off while the e-stop is pressed
        flow_sp = self._flow_sp if (self._pump_enable and not self._estop_pressed) else 0.0
        self._flow += (flow_sp - self._flow) * self._a_pump
        self.t_s += dt_s
        self._draw()

    def _step_hoist(self, dt_s: float, cfg: LabRigConfig) -> None:
        state = resolve_state(self._hoist_estop, self._hoist_latched, self._hoist_enable)
        v = self._v
        if state is DriveState.ENABLED:
            vmax = cfg.hoist_max_m_s
            v_sp = min(max(self._v_sp, -vmax), vmax)
            if (self._upper and v_sp < 0.0) or (self._lower and v_sp > 0.0):
                v_sp = 0.0
            v += (v_sp - v) * self._a_hoist
            if v > 0.0 and self._wob > cfg.overload_kg:
                self._hoist_latched |= HoistFault.OVERLOAD
                v = 0.0
        else:
            v = 0.0  # quick stop / hold: a ball screw stops within one 20 ms step
        pos = self._pos + v * dt_s
        travel = cfg.travel_m
        if pos <= 0.0:
            pos = 0.0
            v = max(v, 0.0)
        elif pos >= travel:
            pos = travel
            v = min(v, 0.0)
        self._upper = pos <= 0.0
        self._lower = pos >= travel
        self._pos = pos
        self._v = v

    def _drill(self, dt_s: float) -> None:
        free = self._pos - self.config.rock_top_m - self._hole  # compression if on bottom
        if self._through or free <= 0.0:
            self._rop = self._rop_raw = 0.0
            return
        wob = self._k * free
        layer = self._stack.layer_at(self._hole)
        if layer is None:  # defensive: the hole is at the bottom of the sample
            self._through = True
            return
        rop_raw = layer.rock.rop_m_s(wob, self._rpm)
        rop = rop_raw
        if layer.founder and rop_raw > 0.0:
            cfg = self.config
            rop = founder_rop_m_s(rop_raw, cfg.founder_threshold_cm_min, cfg.founder_c, cfg.founder_d)
        advance = min(rop * dt_s, free)
        hole = self._hole + advance
        if hole >= self._height:
            hole = self._height
            self._through = True  # the bit breaks out of the bottom of the sample
        self._hole = hole
        self._rop = advance / dt_s
        self._rop_raw = rop_raw

    def _update_contact(self) -> None:
        free = self._pos - self.config.rock_top_m - self._hole
        self._wob = self._k * free if (free > 0.0 and not self._through) else 0.0

    def _step_topdrive(self, dt_s: float, cfg: LabRigConfig) -> None:
        state = resolve_state(self._td_estop, self._td_latched, self._td_enable)
        rpm = self._rpm
        sp = self._rpm_sp
        live = 0
        if abs(sp) > cfg.max_rpm:
            live |= TopdriveFault.LIMIT
            sp = math.copysign(cfg.max_rpm, sp)
        layer = self._stack.layer_at(self._hole)
        rock = layer.rock if layer is not None else self._stack.layers[-1].rock
        if state is DriveState.ENABLED:
            ref = rpm if rpm != 0.0 else sp  # at standstill: the torque needed to start turning
            torque = rock.torque_nm(self._wob, ref) if ref != 0.0 else 0.0
            if abs(torque) > cfg.stall_torque_nm:
                live |= TopdriveFault.OVER_TORQUE
                self._stall_timer += dt_s
                if self._stall_timer >= cfg.stall_time_s - 1e-9:
                    self._td_latched |= TopdriveFault.STALL
            else:
                self._stall_timer = 0.0
            step_max = cfg.topdrive_accel_rpm_s * dt_s
            rpm += min(max((sp - rpm) * self._a_td, -step_max), step_max)
        elif self._td_latched & TopdriveFault.STALL:
            rpm *= self._k_collapse  # the motor cannot turn the loaded bit: RPM collapses
            torque = 0.0
        else:
            quick = state is DriveState.ESTOP or self._td_quick
            rate = cfg.estop_decel_rpm_s if quick else cfg.topdrive_ramp_down_rpm_s
            step_max = rate * dt_s
            rpm -= min(max(rpm, -step_max), step_max)
            torque = rock.torque_nm(self._wob, rpm) if rpm != 0.0 else 0.0
        if abs(rpm) < 1e-3 and state is not DriveState.ENABLED:
            rpm = 0.0
        self._rpm = rpm
        self._torque = torque
        self._td_live = live

    # --- outputs -----------------------------------------------------------------------------
    @property
    def state(self) -> LabRigState:
        """Snapshot of the rig (measurements with this step's noise)."""
        cfg = self.config
        n_hook, n_pos, n_torque, n_rpm, n_flow = self._n
        hoist_bits = self._hoist_latched
        if self._upper:
            hoist_bits |= HoistFault.UPPER_LIMIT
        if self._lower:
            hoist_bits |= HoistFault.LOWER_LIMIT
        hookload = self._wob + cfg.tare_kg + cfg.hookload_noise_kg * n_hook
        layer = self._stack.layer_at(self._hole) if not self._through else None
        contact = self._pos - cfg.rock_top_m
        on_bottom = self._wob > 0.0
        pump_on = self._pump_enable and not self._estop_pressed
        return LabRigState(
            t_s=self.t_s,
            block_pos_m=self._pos + cfg.encoder_noise_m * n_pos,
            block_pos_true_m=self._pos,
            bit_depth_m=self._hole if on_bottom else contact,
            hole_depth_m=self._hole,
            hoist_vel_m_s=self._v,
            wob_kg=self._wob,
            hookload_kg=hookload,
            rpm=self._rpm + (cfg.rpm_noise * n_rpm if self._rpm != 0.0 else 0.0),
            rpm_true=self._rpm,
            torque_nm=self._torque + (cfg.torque_noise_nm * n_torque if self._rpm != 0.0 else 0.0),
            torque_true_nm=self._torque,
            flow_lpm=max(0.0, self._flow + (cfg.flow_noise_lpm * n_flow if self._flow > 0.01 else 0.0)),
            pressure_bar=cfg.pressure_bar_per_lpm2 * self._flow * self._flow,
            rop_m_s=self._rop,
            rop_raw_m_s=self._rop_raw,
            on_bottom=on_bottom,
            target_depth=self._through,
            upper_limit=self._upper,
            lower_limit=self._lower,
            stall=bool(self._td_latched & TopdriveFault.STALL),
            overload=hookload > cfg.loadcell_max_kg,
            estop=self._estop_pressed,
            hoist_state=resolve_state(self._hoist_estop, self._hoist_latched, self._hoist_enable),
            topdrive_state=resolve_state(self._td_estop, self._td_latched, self._td_enable),
            pump_state=PumpState.RUNNING if pump_on else PumpState.OFF,
            hoist_fault=HOIST_FAULT_BY_VALUE[hoist_bits],
            topdrive_fault=TOPDRIVE_FAULT_BY_VALUE[self._td_latched | self._td_live],
            layer=layer.rock.name if layer is not None else "",
        )
