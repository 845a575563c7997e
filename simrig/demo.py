"""A short in-process drill-off on the simulated rig (no bus): WOB steps, ROP, torque, founder.

Stands in for ``make bench`` until the three-process bench lands. It holds each WOB level with
a small PI autodriller on the noisy load cell (as the lab rig's LabVIEW autodriller does), then
measures ROP from the encoder (least-squares slope of the block position, the lab's method)
and averages WOB (hook load − tare) and torque over the second half of each level.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from simrig.bitrock import M_S_TO_CM_MIN
from simrig.formations import FormationStack
from simrig.plant import LabRig, LabRigConfig

DEFAULT_WOB_STEPS_KG = (10.0, 15.0, 20.0, 25.0, 28.0, 30.0, 35.0, 40.0, 45.0, 48.0, 52.0)
#: WOB setpoint ramp between levels, kg/s (the lab rig ramps its WOB setpoint linearly).
RAMP_KG_S = 2.0


@dataclass(frozen=True, slots=True)
class DrillOffPoint:
    """One WOB level of a drill-off (means over the measurement window)."""

    wob_setpoint_kg: float
    wob_kg: float  # mean load-cell WOB (hook load − tare)
    rop_cm_min: float  # encoder ROP (block velocity)
    rop_raw_cm_min: float  # rock-law ROP before the founder layer (truth, for the table)
    torque_nm: float
    stall: bool


class WobHold:
    """PI autodriller: hoist velocity from the filtered load-cell WOB error (pure, fixed step)."""

    #: Proportional gain, (m/s)/kg.
    KP_M_S_PER_KG = 1e-4
    #: Integral gain, (m/s)/(kg·s).
    KI_M_S_PER_KG_S = 8e-5
    #: Low-pass time constant of the WOB measurement, s.
    FILTER_TAU_S = 0.2
    #: Velocity limit, m/s.
    MAX_M_S = 0.005

    def __init__(self) -> None:
        self.wob_filt_kg = 0.0
        self._integral_m_s = 0.0

    def step(self, wob_meas_kg: float, wob_sp_kg: float, dt_s: float) -> float:
        """Velocity setpoint (m/s, down positive) for this step."""
        self.wob_filt_kg += (wob_meas_kg - self.wob_filt_kg) * dt_s / (self.FILTER_TAU_S + dt_s)
        error = wob_sp_kg - self.wob_filt_kg
        self._integral_m_s = min(max(self._integral_m_s + self.KI_M_S_PER_KG_S * error * dt_s, -self.MAX_M_S),
                                 self.MAX_M_S)
        return min(max(self.KP_M_S_PER_KG * error + self._integral_m_s, -self.MAX_M_S), self.MAX_M_S)


def _slope(ts: Sequence[float], ys: Sequence[float]) -> float:
    n = len(ts)
    mt, my = sum(ts) / n, sum(ys) / n
    num = sum((t - mt) * (y - my) for t, y in zip(ts, ys, strict=True))
    den = sum((t - mt) ** 2 for t in ts)
    return num / den if den > 0.0 else 0.0


def drill_off(
    formation: FormationStack,
    wob_steps_kg: Sequence[float] = DEFAULT_WOB_STEPS_KG,
    rpm: float = 200.0,
    hold_s: float = 20.0,
    seed: int = 0,
    dt_s: float = 0.02,
) -> list[DrillOffPoint]:
    """Drill-off test: hold each WOB for ``hold_s`` at ``rpm``; stops at the first stall."""
    cfg = LabRigConfig(formation=formation)
    cfg.initial_block_pos_m = cfg.rock_top_m  # start with the bit tagged on the rock top
    rig = LabRig(cfg, rng=seed)
    rig.enable_hoist(True)
    rig.enable_topdrive(True)
    rig.set_rpm(rpm)
    rig.set_flow(10.0)
    rig.enable_pump(True)
    for _ in range(round(2.0 / dt_s)):  # spin up off the rock before loading the bit
        rig.step(dt_s)
    hold = WobHold()
    steps = round(hold_s / dt_s)
    points: list[DrillOffPoint] = []
    target = 0.0
    for wob_sp in wob_steps_kg:
        ts: list[float] = []
        pos: list[float] = []
        wob_sum = torque_sum = raw_sum = 0.0
        for i in range(steps):
            s = rig.state
            ramp = RAMP_KG_S * dt_s
            target = min(target + ramp, wob_sp) if target < wob_sp else max(target - ramp, wob_sp)
            rig.set_hoist_velocity(hold.step(s.hookload_kg - cfg.tare_kg, target, dt_s))
            rig.step(dt_s)
            if i >= steps // 2:
                s = rig.state
                ts.append(s.t_s)
                pos.append(s.block_pos_m)
                wob_sum += s.hookload_kg - cfg.tare_kg
                torque_sum += s.torque_nm
                raw_sum += s.rop_raw_m_s
        n = len(ts)
        stall = rig.state.stall
        points.append(DrillOffPoint(wob_sp, wob_sum / n, _slope(ts, pos) * M_S_TO_CM_MIN,
                                    raw_sum / n * M_S_TO_CM_MIN, torque_sum / n, stall))
        if stall or rig.state.target_depth:
            break
    return points


def format_table(columns: dict[str, list[DrillOffPoint]]) -> str:
    """Side-by-side table: one column group (WOB, ROP, torque) per run."""
    names = list(columns)
    head1 = f"{'WOB set':>8} | " + " | ".join(f"{name:^27}" for name in names)
    head2 = f"{'kg':>8} | " + " | ".join(f"{'WOB kg':>8} {'ROP cm/min':>10} {'T N.m':>6}" for _ in names)
    lines = [head1, head2, "-" * len(head2)]
    rows = max(len(points) for points in columns.values())
    for i in range(rows):
        wob_sp = next(points[i].wob_setpoint_kg for points in columns.values() if i < len(points))
        cells = []
        for name in names:
            points = columns[name]
            if i >= len(points):
                cells.append(f"{'':>27}")
                continue
            p = points[i]
            rop = "STALL" if p.stall else f"{p.rop_cm_min:.2f}"
            cells.append(f"{p.wob_kg:>8.1f} {rop:>10} {p.torque_nm:>6.2f}")
        lines.append(f"{wob_sp:>8.1f} | " + " | ".join(cells))
    return "\n".join(lines)
