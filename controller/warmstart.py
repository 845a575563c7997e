"""Warm start (thesis Section 5.2, model-based initialisation): a WOB step test, a local quadratic, then ES.

The thesis suggests starting ES from a model's "good guess" of the optimum instead of wherever the
driller happened to be. :class:`WarmStart` wraps a seeker (``WobSeeker`` or ``WobRpmSeeker``):

1. **step test** - before the seeker's first excitation period, the base WOB climbs a staircase
   ``WOB0, WOB0 + step, ...`` inside the a-priori limits, holding each level ``hold_s`` and averaging
   the seeker's own objective ``J`` over the last ``hold_s - settle_s`` of it (the autodriller and
   the ROP filter settle first). The climb stops at the first level that is worse than the best
   one so far (the optimum is behind), at the WOB limit (``wob_max - A - margin``, so the seeker
   keeps room for its dither), or when the torque projected for the next level (linear in the
   levels' mean torques) reaches ``torque_fraction * T_limit`` - the test never drives into the
   torque constraint the seeker itself would stop at.
2. **model** - a least-squares quadratic ``J(WOB)`` through the best level and its neighbours; the
   start point is its vertex clipped to the tested neighbourhood (no extrapolation beyond one
   step) and to the limits; a non-concave fit (for maximisation) falls back to the best level.
3. **ES** - the wrapped seeker is reset at that WOB and takes over; it corrects the model error.

Pure: driven by ``step(sample, dt)`` like the seekers; no clock. The step test reports
``adapting=False`` so a drilling program still counts it as excitation (not optimisation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from controller.es_gain import KestenGains, gain_of
from controller.es_gain import apply as apply_gains
from controller.sample import Sample, SeekerState, Setpoint
from controller.warmstart2d import Box, TrustRegionTest
from gateway.contract.errors import ConfigError


class WarmStartable(Protocol):
    """What :class:`WarmStart` needs of the wrapped seeker (both seekers have it)."""

    wob0: float
    MAXIMISE: bool

    def objective(self, sample: Sample) -> float: ...

    def observe(self, sample: Sample, dt: float) -> None: ...

    def step(self, sample: Sample, dt: float) -> Setpoint: ...

    def reset(self, wob0: float | None = None) -> None: ...

    @property
    def state(self) -> SeekerState: ...


@dataclass(frozen=True)
class StepTestConfig:
    """The staircase (units in the names). Lab defaults: 5 kg steps of 12 s (6 s settling)."""

    step_kg: float = 5.0
    hold_s: float = 12.0
    settle_s: float = 6.0
    max_levels: int = 8
    #: Stop before a level whose projected torque exceeds this fraction of the seeker's limit.
    torque_fraction: float = 0.9
    #: Upper WOB of the test, kg; None: the seeker's a-priori maximum minus amplitude and margin.
    wob_max_kg: float | None = None
    #: WOB+RPM seeker: after the WOB stage, an RPM staircase of this step at the fitted WOB
    #: (up first; down instead if the first step up is worse); 0 = WOB only.
    rpm_step: float = 0.0
    #: "staircase" (the WOB staircase above) or "trust_region" (WOB+RPM seeker: the 2-D sequential
    #: design of controller.warmstart2d; ``step_kg``/``rpm_step`` are its initial half-widths).
    design: str = "staircase"
    #: Trust region: most points held in one test.
    max_points: int = 16
    #: Trust region: run the test again, around the current base, when the seeker's formation
    #: guard detects a change (the seeker needs ``formation_guard=GuardConfig()``).
    reexcite: bool = False
    #: After the test, adapt the ES gains by Kesten's rule (controller.es_gain): full gain while
    #: the base keeps moving one way, less once it reverses (the optimum found), never above 1x.
    kesten: bool = False

    def __post_init__(self) -> None:
        if not (self.step_kg > 0 and self.hold_s > 0 and 0 <= self.settle_s < self.hold_s and self.max_levels >= 2):
            raise ConfigError(f"warm start step test needs step > 0, 0 <= settle < hold, >= 2 levels: {self}")
        if not 0.0 < self.torque_fraction <= 1.0:
            raise ConfigError(f"warm start torque_fraction must be in (0, 1], got {self.torque_fraction}")
        if self.design not in ("staircase", "trust_region"):
            raise ConfigError(f"warm start design must be 'staircase' or 'trust_region', got {self.design!r}")
        if self.design == "trust_region" and not (self.rpm_step > 0 and self.max_points >= 6):
            raise ConfigError(f"trust-region warm start needs rpm_step > 0 and max_points >= 6: {self}")

    @classmethod
    def lab(cls) -> StepTestConfig:
        """Lab rig (Article 2 plant, 50 Hz): 5 kg steps, 12 s each."""
        return cls()

    @classmethod
    def full_scale(cls, rpm_step: float = 0.0) -> StepTestConfig:
        """Full-scale rig (Article 1/3 plants, 1 s steps): 1000 kg steps of 120 s (60 s settling)."""
        return cls(step_kg=1000.0, hold_s=120.0, settle_s=60.0, max_levels=12, rpm_step=rpm_step)

    @classmethod
    def lab_2d(cls) -> StepTestConfig:
        """Lab rig, WOB+RPM seeker (50 Hz): trust region from +-5 kg / +-30 rpm, 12 s per point
        (6 s settling, as ``lab()``), at most 12 points (<= 144 s), Kesten gains after it."""
        return cls(step_kg=5.0, rpm_step=30.0, hold_s=12.0, settle_s=6.0, design="trust_region",
                   max_points=12, kesten=False)

    @classmethod
    def full_scale_2d(cls) -> StepTestConfig:
        """Article 3 plant (WOB+RPM, 1 s steps): trust region from +-1500 kg / +-12 rpm, 60 s per point
        (15 s settling: actuator lags 4 s / 3 s), at most 16 points, re-run on a formation change,
        Kesten gains after it."""
        return cls(step_kg=1500.0, rpm_step=12.0, hold_s=60.0, settle_s=15.0, design="trust_region",
                   max_points=16, reexcite=True, kesten=True)


@dataclass(frozen=True)
class Level:
    """One tested level: WOB setpoint, mean measured WOB, mean objective and torque over the hold."""

    wob_sp_kg: float
    wob_kg: float
    objective: float
    torque_nm: float


def quadratic_optimum(wob_kg: list[float], j: list[float], maximise: bool, lo_kg: float, hi_kg: float) -> float:
    """Vertex of the least-squares quadratic ``J(WOB)`` through the best point and its neighbours.

    Clipped to the span of the points used and to ``[lo_kg, hi_kg]``; the best point itself when
    fewer than three points are given or the fit has the wrong curvature.
    """
    if not wob_kg:
        raise ValueError("quadratic_optimum needs at least one point")
    sign = 1.0 if maximise else -1.0
    best = max(range(len(j)), key=lambda i: sign * j[i])
    fallback = min(max(wob_kg[best], lo_kg), hi_kg)
    if len(j) < 3:
        return fallback
    first = min(max(best - 1, 0), len(j) - 3)
    xs = np.asarray(wob_kg[first : first + 3], dtype=float)
    ys = np.asarray(j[first : first + 3], dtype=float)
    a, b, _ = np.polyfit(xs, ys, 2)
    if not sign * a < 0.0:  # not concave (maximise) / convex (minimise): no interior optimum
        return fallback
    vertex = -b / (2.0 * a)
    return float(min(max(vertex, xs.min(), lo_kg), xs.max(), hi_kg))


class WarmStart:
    """``step(sample, dt) -> Setpoint``: the step test, then the wrapped seeker from the fitted optimum."""

    def __init__(self, seeker: WarmStartable, config: StepTestConfig | None = None) -> None:
        self.seeker = seeker
        self.config = c = config if config is not None else StepTestConfig()
        limits = seeker.config.limits  # type: ignore[attr-defined]
        amplitude = _amplitude(seeker)
        top = limits.wob_max_kg - amplitude - limits.margin_wob_kg
        self._lo_kg = limits.wob_min_kg + amplitude + limits.margin_wob_kg
        self._hi_kg = top if c.wob_max_kg is None else min(top, c.wob_max_kg)
        self._torque_limit_nm = float(seeker.config.torque_limit_nm)  # type: ignore[attr-defined]
        self._maximise = bool(seeker.MAXIMISE)
        self._rpm = float(getattr(seeker.config, "rpm", getattr(seeker, "rpm0", 0.0)))  # type: ignore[attr-defined]
        self.levels: list[Level] = []
        self.start_wob_kg: float | None = None
        self.fitted_wob_kg: float | None = None
        self.fitted_wob_kg_pending: float | None = None
        self.stop_reason = ""
        self._level_sp = float(seeker.wob0)
        self._t_in_level = 0.0
        self._acc: list[tuple[float, float, float]] = []
        self._state = SeekerState()
        #: RPM stage (WOB+RPM seeker with ``rpm_step``): levels as (rpm, objective), the fit.
        self.rpm_levels: list[tuple[float, float]] = []
        self.fitted_rpm: float | None = None
        self._rpm_stage = False
        self._rpm_dir = 1.0
        self._rpm0 = self._rpm
        lim = seeker.config.limits  # type: ignore[attr-defined]
        amp_rpm = float(getattr(seeker.config, "amplitude_rpm", 0.0))
        self._rpm_lo = lim.rpm_min + amp_rpm + lim.margin_rpm
        self._rpm_hi = lim.rpm_max - amp_rpm - lim.margin_rpm
        #: Trust-region design (WOB+RPM): the running test, how often it was re-run.
        self._tr: TrustRegionTest | None = None
        self.reexcitations = 0
        self._changes_seen = 0
        self._gains: KestenGains | None = None
        self._full_gains = {k: v for k, v in (("wob", gain_of(seeker.config, "wob")),  # type: ignore[attr-defined]
                                              ("rpm", gain_of(seeker.config, "rpm"))) if v is not None}  # type: ignore[attr-defined]
        if c.design == "trust_region":
            if not hasattr(seeker, "rpm0"):
                raise ConfigError("the trust-region warm start needs the WOB+RPM seeker")
            self._start_trust_region(float(seeker.wob0), float(seeker.rpm0))  # type: ignore[attr-defined]

    @property
    def testing(self) -> bool:
        """True while the step test runs (before the wrapped seeker takes over)."""
        if self._tr is not None:
            return not self._tr.done
        return self.fitted_wob_kg is None

    @property
    def state(self) -> SeekerState:
        return self.seeker.state if not self.testing else self._state

    @property
    def wob0(self) -> float:
        if not self.testing:
            return self.seeker.wob0
        if self._tr is not None:
            return self._tr.target[0]
        return float(self.fitted_wob_kg_pending) if self._rpm_stage else self._level_sp  # type: ignore[arg-type]

    def objective(self, sample: Sample) -> float:
        return self.seeker.objective(sample)

    def observe(self, sample: Sample, dt: float) -> None:
        """Ramp-up samples go to the wrapped seeker (its windows are reset when it takes over)."""
        self.seeker.observe(sample, dt)

    def step(self, sample: Sample, dt: float) -> Setpoint:
        if self._tr is not None:
            return self._trust_region_step(sample, dt)
        if not self.testing:
            return self.seeker.step(sample, dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"Expected seeker dt to be a finite value > 0 s, but got {dt!r}.")
        if self._rpm_stage:
            return self._rpm_step(sample, dt)
        c = self.config
        j = self.seeker.objective(sample)
        self._t_in_level += dt
        if self._t_in_level > c.settle_s and math.isfinite(j):
            self._acc.append((sample.wob, j, sample.torque))
        if sample.torque >= self._torque_limit_nm:
            # A level that already violates the limit ends the test at once (and is not used).
            self._acc.clear()
            self._finish("torque limit reached during the step test", exclude_sp=self._level_sp)
            return self.seeker.step(sample, dt)
        if self._t_in_level >= c.hold_s - 1e-9:
            self._close_level()
            reason = self._stop_reason()
            if reason:
                self._finish(reason)
                if self._rpm_stage:
                    w = float(self.fitted_wob_kg_pending)  # type: ignore[arg-type]
                    return Setpoint(wob=w, rpm=self._rpm, wob0=w, rpm0=self._rpm)
                return self.seeker.step(sample, dt)
            self._level_sp += c.step_kg
            self._t_in_level = 0.0
        self._state = SeekerState(objective=j, t_avg=sample.torque)
        return Setpoint(wob=self._level_sp, rpm=self._rpm, wob0=self._level_sp, rpm0=self._rpm)

    # --- internals -----------------------------------------------------------------------------
    def _start_trust_region(self, wob_kg: float, rpm: float) -> None:
        c = self.config
        self._tr = TrustRegionTest(
            step_kg=c.step_kg, step_rpm=c.rpm_step, hold_s=c.hold_s, settle_s=c.settle_s, max_points=c.max_points,
            torque_fraction=c.torque_fraction, torque_limit_nm=self._torque_limit_nm, maximise=self._maximise,
            centre=(wob_kg, rpm), box=Box(self._lo_kg, self._hi_kg, self._rpm_lo, self._rpm_hi))
        self.fitted_wob_kg = self.fitted_rpm = None
        self.start_wob_kg = wob_kg

    def _trust_region_step(self, sample: Sample, dt: float) -> Setpoint:
        tr = self._tr
        assert tr is not None
        if tr.done:
            sp = self.seeker.step(sample, dt)
            if self._gains is not None:
                self._gains.update(self.seeker)
            changes = int(getattr(self.seeker, "formation_changes", 0))
            if not (self.config.reexcite and changes > self._changes_seen):
                return sp
            # The rock changed under ES: a fresh 2-D test around the current base, not an ES crawl.
            self.reexcitations += 1
            if self._gains is not None:
                apply_gains(self.seeker, self._full_gains)
                self._gains = None
            self._start_trust_region(float(self.seeker.wob0), float(self.seeker.rpm0))  # type: ignore[attr-defined]
            tr = self._tr
            assert tr is not None
            w, r = tr.target
            return Setpoint(wob=w, rpm=r, wob0=w, rpm0=r)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"Expected seeker dt to be a finite value > 0 s, but got {dt!r}.")
        j = self.seeker.objective(sample)
        tr.step(j, sample.torque, dt)
        self._state = SeekerState(objective=j, t_avg=sample.torque)
        if tr.done:
            w, r = tr.result  # type: ignore[misc]
            self.fitted_wob_kg, self.fitted_rpm = w, r
            self.stop_reason = tr.stop_reason
            self.seeker.reset(wob0=w, rpm0=r)  # type: ignore[call-arg]
            self._changes_seen = 0  # reset() zeroes the seeker's counter
            if self.config.kesten:
                self._gains = KestenGains(self.seeker, int(self.seeker.window_samples))  # type: ignore[attr-defined]
        else:
            w, r = tr.target
        return Setpoint(wob=w, rpm=r, wob0=w, rpm0=r)

    def _close_level(self) -> None:
        if self._acc:
            w, j, t = (float(np.mean([a[i] for a in self._acc])) for i in range(3))
            self.levels.append(Level(self._level_sp, w, j, t))
        self._acc.clear()

    def _stop_reason(self) -> str:
        c = self.config
        if not self.levels:
            return "no valid samples in the first level"
        sign = 1.0 if self._maximise else -1.0
        best = max(self.levels, key=lambda lv: sign * lv.objective)
        if best is not self.levels[-1]:
            return "objective fell: optimum passed"
        if len(self.levels) >= c.max_levels:
            return "level count"
        nxt = self._level_sp + c.step_kg
        if nxt > self._hi_kg + 1e-9:
            return "WOB limit"
        if math.isfinite(self._torque_limit_nm) and self._projected_torque_nm(nxt) >= (
            c.torque_fraction * self._torque_limit_nm
        ):
            return "torque projected over the limit"
        return ""

    def _projected_torque_nm(self, wob_kg: float) -> float:
        last = self.levels[-1]
        if len(self.levels) >= 2:
            prev = self.levels[-2]
            dw = last.wob_kg - prev.wob_kg
            slope = (last.torque_nm - prev.torque_nm) / dw if abs(dw) > 1e-9 else 0.0
        else:
            slope = last.torque_nm / last.wob_kg if last.wob_kg > 0 else 0.0
        return last.torque_nm + max(slope, 0.0) * (wob_kg - last.wob_kg)

    def _rpm_step(self, sample: Sample, dt: float) -> Setpoint:
        """RPM staircase at the fitted WOB: hold, average J, move on until J gets worse."""
        c = self.config
        j = self.seeker.objective(sample)
        self._t_in_level += dt
        if self._t_in_level > c.settle_s and math.isfinite(j):
            self._acc.append((sample.rpm, j, sample.torque))
        if self._t_in_level >= c.hold_s - 1e-9:
            if self._acc:
                self.rpm_levels.append((self._rpm, float(np.mean([a[1] for a in self._acc]))))
            self._acc.clear()
            self._t_in_level = 0.0
            nxt = self._next_rpm()
            if nxt is None:
                self._finish_rpm()
                return self.seeker.step(sample, dt)
            self._rpm = nxt
        self._state = SeekerState(objective=j, t_avg=sample.torque)
        w = float(self.fitted_wob_kg_pending)  # type: ignore[arg-type]
        return Setpoint(wob=w, rpm=self._rpm, wob0=w, rpm0=self._rpm)

    def _next_rpm(self) -> float | None:
        sign = 1.0 if self._maximise else -1.0
        lv = self.rpm_levels
        if not lv or len(lv) >= self.config.max_levels:
            return None
        best = max(lv, key=lambda x: sign * x[1])
        if len(lv) == 2 and best is lv[0] and self._rpm_dir > 0:
            self._rpm_dir = -1.0  # up was worse: try down from the start
            nxt = lv[0][0] - self.config.rpm_step
        elif best is not lv[-1]:
            return None
        else:
            nxt = self._rpm + self._rpm_dir * self.config.rpm_step
        return nxt if self._rpm_lo - 1e-9 <= nxt <= self._rpm_hi + 1e-9 else None

    def _finish_rpm(self) -> None:
        pts = sorted(self.rpm_levels)
        fitted = quadratic_optimum([p[0] for p in pts], [p[1] for p in pts], self._maximise,
                                   self._rpm_lo, self._rpm_hi) if pts else self._rpm0
        self.fitted_rpm = fitted
        self._rpm_stage = False
        self.fitted_wob_kg = self.fitted_wob_kg_pending
        self.seeker.reset(wob0=self.fitted_wob_kg, rpm0=fitted)  # type: ignore[call-arg]

    def _finish(self, reason: str, exclude_sp: float | None = None) -> None:
        levels = [lv for lv in self.levels if lv.wob_sp_kg != exclude_sp]
        self.stop_reason = reason
        self.start_wob_kg = float(self.seeker.wob0)
        if levels:
            # Fit on the levels' setpoints (what the seeker will command); the measured means
            # differ from them only by the autodriller's offset.
            fitted = quadratic_optimum([lv.wob_sp_kg for lv in levels], [lv.objective for lv in levels],
                                       self._maximise, self._lo_kg, self._hi_kg)
            if exclude_sp is not None:
                fitted = min(fitted, max(lv.wob_sp_kg for lv in levels))
        else:
            fitted = min(max(self.start_wob_kg, self._lo_kg), self._hi_kg)
        if self.config.rpm_step > 0.0 and hasattr(self.seeker, "rpm0") and exclude_sp is None:
            # WOB+RPM: go on with the RPM staircase at the fitted WOB (still testing).
            self.fitted_wob_kg_pending = fitted
            self._rpm_stage = True
            self._t_in_level = 0.0
            self._acc.clear()
            return
        self.fitted_wob_kg = fitted
        self.seeker.reset(wob0=fitted)


def _amplitude(seeker: object) -> float:
    cfg = seeker.config  # type: ignore[attr-defined]
    return float(getattr(cfg, "amplitude_kg", getattr(cfg, "amplitude_wob_kg", 0.0)))
