"""Single-variable WOB extremum seeker maximising ``J = ROP - mu*WOB`` (Articles 1-2: Eq. 2-15).

Per :meth:`WobSeeker.step` (``dt`` seconds after the previous call):

1. ``J = ROP*rop_scale - mu*WOB`` (Eq. 2); ``rop_scale`` converts the sample's m/h into the unit
   ``mu`` is tuned in (lab: cm/min, so ``rop_scale = 100/60``);
2. push ``(WOB, T, J)`` into a ``P/dt``-sample window (Eq. 6, 9);
3. once the window since the first ``step`` is full: ``a = dJ/dWOB`` and ``alpha = dT/dWOB`` by
   least squares on the measured WOB (Eq. 6-7, 9-10); ``WOB_0 += gamma*a*dt`` (Eq. 8);
4. predictive gate (Eq. 11, Article 2 form: only blocks increases), reactive PI on a short torque
   average (Eq. 12-14), a-priori WOB limits;
5. ``WOB_0 -= lambda`` (Eq. 15, applied every step so the reduction persists after recovery);
   setpoint ``WOB_0 + A*sq(t)`` (Eq. 4-5); RPM stays at the configured value.

Gains: ``gamma`` is per second (Eq. 8). Table 1 of Article 2 lists 0.006 kg^2/cm, which gives the
reported speed when applied once per 50 Hz sample (models.md Section 2), i.e. gamma = 0.3 per
second at dt = 0.02 s - that is what :meth:`WobSeeker.article2_lab` configures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from controller.constraints import AprioriLimits, ReactiveReset
from controller.formation_guard import GuardConfig
from controller.objectives import mse_mpa, rop_minus_mu_wob, rop_over_mse
from controller.sample import Sample, SeekerState, Setpoint
from controller.seeker_base import SeekerBase
from controller.seeker_checks import require_choice, require_positive, require_window_periods, window_samples
from controller.seeker_parts import PRODUCT_PARTS, SeekerParts
from gateway.contract.units import CM_MIN_PER_M_H

_WOB, _T, _J = 0, 1, 2

#: Objectives of the WOB seeker.
OBJECTIVES = ("rop_mu_wob", "rop_over_mse", "mse")



@dataclass(frozen=True)
class WobSeekerConfig:
    """Tuning of :class:`WobSeeker` (units in the names; ``J`` unit = ROP unit after ``rop_scale``)."""

    wob0_kg: float
    rpm: float
    amplitude_kg: float
    period_s: float
    #: mu of Eq. (2), J-unit per kg (lab: cm/min/kg; full scale: m/h/kg).
    mu: float
    #: gamma of Eq. (8), kg^2 per J-unit per s.
    gain: float
    #: Nominal sample interval, s; sets the window length ``P/dt``.
    dt_s: float
    #: Multiplies the sample's ROP (m/h) into the J unit.
    rop_scale: float = 1.0
    torque_limit_nm: float = math.inf
    safety_factor: float = 3.0
    kp_kg_per_nm: float = 0.5
    ki_kg_per_nm_s: float = 0.25
    reactive_reset: ReactiveReset = ReactiveReset.AFTER_RECOVERY
    #: Torque averaging for the reactive constraint, s (Article 1: T_avg over 5 s); 0 = raw torque.
    reactive_avg_s: float = 5.0
    limits: AprioriLimits = field(default_factory=AprioriLimits)
    #: Formation-change guard (controller.formation_guard); None = off (the articles' behaviour).
    formation_guard: GuardConfig | None = None
    #: Least-squares window in excitation periods (n >= 1; Articles 2-3 discuss longer windows).
    window_periods: int = 1
    #: Square wave: "half_open" (Article 1 Eq. 5) or "sgn_sin" (Articles 2-3, zeros at the switches).
    square_wave: str = "half_open"
    #: Predictive gate blocks WOB changes in both directions (Article 1 Eq. 11) instead of only
    #: increases (Article 2 Eq. 11, the default).
    gate_both_directions: bool = False
    #: Objective: "rop_mu_wob" (Eq. 2, maximised), "rop_over_mse" (thesis 5.2, maximised) or "mse"
    #: (minimised). ``mu``/``rop_scale`` apply to rop_mu_wob only; ``gain`` must suit the objective's
    #: gradient (the lab CLI picks one per objective).
    objective: str = "rop_mu_wob"
    #: Bit diameter for the MSE objectives, in.
    bit_diameter_in: float = 12.25
    #: Reactive form of Article 1: lambda is an offset on the setpoint (``WOB_SP = WOB_0 + d -
    #: lambda``, lambda = Kp*e + Ki*Psi*dt held while Psi is), not subtracted from WOB_0 every step.
    reactive_offset: bool = False
    #: Seconds after each square-wave switch whose samples are kept out of the least squares
    #: (0 = all samples, the articles). With ROP from a filter on the block position, the
    #: autodriller's and the filter's transient after a switch correlates with the dither and
    #: biases dJ/dWOB (controller_algorithms.md, "Settled samples").
    lsq_settle_s: float = 0.0

    def __post_init__(self) -> None:
        require_positive("WobSeeker", self, ("period_s", "dt_s"))
        require_window_periods("WobSeeker", self.window_periods)
        require_choice("WobSeeker", "objective", self.objective, OBJECTIVES)
        window_samples("excitation period", self.period_s, self.dt_s)

    @property
    def wob_amplitude_kg(self) -> float:
        """WOB dither amplitude ``A`` (the predictive gate's and the a-priori limits' margin)."""
        return self.amplitude_kg

    @property
    def window_samples(self) -> int:
        """Least-squares window length: ``window_periods`` excitation periods, ``n*P/dt`` samples."""
        return int(self.window_periods) * window_samples("excitation period", self.period_s, self.dt_s)


class WobSeeker(SeekerBase):
    """Constrained single-variable ES on WOB (Articles 1-2): ``step(sample, dt) -> Setpoint``."""

    X_COLUMNS = (_WOB,)
    T_COLUMN = _T
    J_COLUMN = _J

    def __init__(self, config: WobSeekerConfig, parts: SeekerParts = PRODUCT_PARTS) -> None:
        super().__init__(config, parts)
        self.config: WobSeekerConfig = config
        #: Whether the objective is maximised (ROP - mu*WOB, ROP/MSE) or minimised (MSE).
        self.MAXIMISE = config.objective != "mse"
        self._sq = self._square_wave(config.amplitude_kg, config.period_s)
        self.reset()

    # --- presets -------------------------------------------------------------------------------
    @classmethod
    def article2_lab(cls, wob0: float = 15.0, **overrides: Any) -> WobSeeker:
        """Article 2 Table 1 (lab rig, 50 Hz): A = 2.5 kg, P = 40 s, mu = 0.1 cm/min/kg, gamma 0.006 per sample.

        Constraint defaults are Experiment 2's (``K_P = 0.004 kg/Nm``, ``K_I = 0.01 kg/Nm/s``,
        SF = 3) with no torque limit; pass ``torque_limit_nm=4.5`` to enable them.
        """
        base = WobSeekerConfig(
            wob0_kg=wob0, rpm=200.0, amplitude_kg=2.5, period_s=40.0, mu=0.1, gain=0.006 / 0.02, dt_s=0.02,
            bit_diameter_in=2.8 / 2.54,
            rop_scale=CM_MIN_PER_M_H, kp_kg_per_nm=0.004, ki_kg_per_nm_s=0.01, reactive_avg_s=1.0,
            limits=AprioriLimits(wob_min_kg=0.0, wob_max_kg=50.0),
        )  # fmt: skip
        return cls._preset(base, overrides)

    @classmethod
    def article2_openlab(cls, wob0: float = 7000.0, **overrides: Any) -> WobSeeker:
        """Article 2 Table 2 (OpenLab 12 1/4 in): A = 500 kg, P = 180 s, mu = 0.0035 m/h/kg, gamma = 1500, dt = 0.1 s.

        The article does not list K_P/K_I for OpenLab; Article 1's 0.5 kg/Nm and 0.25 kg/Nm/s are used.
        """
        base = WobSeekerConfig(
            wob0_kg=wob0, rpm=100.0, amplitude_kg=500.0, period_s=180.0, mu=0.0035, gain=1500.0, dt_s=0.1,
        )  # fmt: skip
        return cls._preset(base, overrides)

    @classmethod
    def article1(cls, wob0: float = 2000.0, *, noisy: bool = False, **overrides: Any) -> WobSeeker:
        """Article 1 Table 1 (OpenLab 8 1/2 in): A = 200 kg, P = 240 s, mu = 0.005 m/h/kg, dt = 1 s.

        gamma = 400 kg^2*h/m/s (Sims 1-2) or 250 with ``noisy=True`` (Sims 3-4); K_P 0.5, K_I 0.25,
        SF 3, 5 s torque average; the integral is never reset (Eq. 13), lambda is an offset on the
        setpoint (Eq. 14-15) and the predictive gate stops adaptation in both directions (Eq. 11).
        """
        base = WobSeekerConfig(
            wob0_kg=wob0, rpm=150.0, amplitude_kg=200.0, period_s=240.0, mu=0.005,
            gain=250.0 if noisy else 400.0, dt_s=1.0, reactive_reset=ReactiveReset.NEVER, bit_diameter_in=8.5,
            gate_both_directions=True, reactive_offset=True,
        )  # fmt: skip
        return cls._preset(base, overrides)

    # --- public API ----------------------------------------------------------------------------
    def reset(self, wob0: float | None = None) -> None:
        """Empty the windows and restart the excitation at the given (or configured) base WOB."""
        self.wob0 = float(self.config.wob0_kg if wob0 is None else wob0)
        self._reset_learning()

    def objective(self, sample: Sample) -> float:
        """``J = ROP*rop_scale - mu*WOB`` (Eq. 2), ROP/MSE or MSE (``inf`` when ROP <= 0)."""
        c = self.config
        if c.objective == "rop_mu_wob":
            return rop_minus_mu_wob(sample.rop * c.rop_scale, sample.wob, c.mu)
        mse = mse_mpa(sample.wob, c.rpm, sample.torque, sample.rop, self._area_mm2)
        return mse if c.objective == "mse" else (rop_over_mse(sample.rop, mse) if math.isfinite(mse) else math.inf)

    def observe(self, sample: Sample, dt: float) -> None:
        """Record a sample into the windows without exciting or adapting (ramp-up, constant-WOB drilling)."""
        self._check_dt(dt)
        j = self.objective(sample)
        self._torque_avg.push(sample.torque)
        if not math.isfinite(j):
            return  # MSE without ROP (off bottom): nothing to learn from
        self._window.push((sample.wob, sample.torque, j))
        self._state = replace(self._state, objective=j, t_avg=self._window.mean(_T))

    def step(self, sample: Sample, dt: float) -> Setpoint:
        """Record ``sample`` (measured ``dt`` s after the previous call), adapt, and return the next setpoint."""
        c = self.config
        self._begin_step(dt)
        j = self.objective(sample)
        valid = math.isfinite(j)
        if not valid:
            self._rejected += 1
        elif self._settled(dt):  # lsq_settle_s: switch transients stay out of the window
            self._record((sample.wob, sample.torque, j))
            self._rejected += 1
        t_avg = self._window.mean(_T)
        delta = 0.0
        adapting = valid and self._fit()
        if adapting:
            delta = (1.0 if self.MAXIMISE else -1.0) * c.gain * self._g_j[0] * dt
        predictive, lam = self._constrain(delta > 0.0, t_avg, sample.torque, dt)
        if predictive or self._reactive.active:
            delta = 0.0
        limited = c.limits.allow_wob(self.wob0, c.amplitude_kg, delta)
        apriori = limited != delta
        delta = limited
        d = self._sq(self._tau_s)
        if c.reactive_offset:
            # Article 1: the penalty is an offset; its integral part stays as long as Psi does.
            r = self._reactive
            lam = r.kp_kg_per_nm * r.error_nm + r.ki_kg_per_nm_s * r.psi_nm * dt
            self.wob0 = c.limits.clamp_wob(self.wob0 + delta)
            wob_sp = c.limits.clamp_wob(self.wob0 + d - lam)
        else:
            self.wob0 = c.limits.clamp_wob(self.wob0 + delta - lam)
            wob_sp = c.limits.clamp_wob(self.wob0 + d)
        self._state = SeekerState(
            steps=self._steps,
            objective=j,
            g_wob=self._g_j[0],
            g_torque=self._g_t,
            t_avg=t_avg,
            adapt_wob=delta,
            penalty_kg=lam,
            psi_nm=self._reactive.psi_nm,
            excitation_wob=d,
            adapting=adapting,
            predictive_active=predictive,
            reactive_active=self._reactive.active,
            apriori_active=apriori,
            rejected_samples=self._rejected,
        )
        return Setpoint(wob=wob_sp, rpm=c.rpm, wob0=self.wob0, rpm0=c.rpm)

    def _settled(self, dt: float) -> bool:
        """The sample was taken ``lsq_settle_s`` or more after the last switch of the square wave."""
        settle = self.config.lsq_settle_s
        if settle <= 0.0:
            return True
        # The sample answers the setpoint of the previous step (excitation time tau - dt).
        since_switch = (self._tau_s - dt) % (self.config.period_s / 2.0)
        return since_switch >= settle - 1e-9
