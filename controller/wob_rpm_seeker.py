"""Two-variable (WOB + RPM) extremum seeker minimising MSE, Article 3 (Eq. 7-20, Table 3) and models.md Section 1.

Loop per call of :meth:`WobRpmSeeker.step` (``dt`` seconds after the previous one):

1. ``J = MSE*(1 + rho*max(0, ROP - ROP_lim)/ROP_lim)`` from the sample (Eq. 6, 13);
2. push ``(WOB, RPM, T, J)`` into the ``P_wob/dt``-sample window; ``T_avg`` = window mean;
3. once the window since the first ``step`` is full: least squares of J on ``[1, WOB, RPM]``
   (measured values) -> ``g_wob, g_rpm`` (Eq. 9-10), of T on ``[1, WOB]`` -> ``g_T`` (Eq. 14-15);
   ``adapt = gamma*sat(g - k, sigma)*dt`` (Eq. 11-12);
4. predictive gate (Eq. 16), reactive PI (Eq. 17-20), a-priori limits (Section 3.2.3);
5. ``WOB_0 -= adapt_wob + lambda``, ``RPM_0 -= adapt_rpm``; setpoints ``base + A*sq`` (Eq. 7-8),
   WOB and RPM square waves in phase, ``P_wob = 2*P_rpm`` (Appendix A).

Mapping to the reference procedure (models.md Section 1), for the seeker
``controller.reproduce.reference_seeker.reference_article3_seeker(wob0, rpm0)`` driven with
``dt = 1``: at loop index ``i`` the plant applies the setpoint
produced at ``i - 1`` (the initial values for ``i <= 61``), computes ``ROP, T``, and the harness
calls ``observe(Sample(WOB, RPM, T, ROP), 1.0)`` for ``i = 1..60`` and
``setpoint = step(Sample(...), 1.0)`` for ``i >= 61``; ``setpoint.wob`` / ``.rpm`` are the
reference's ``WOB_SP`` / ``RPM_SP`` at ``i``, applied by the actuators at ``i + 1``. The seeker's
step count ``n = i - 60`` gives ``sq(i, 60, P) = +1`` iff ``n mod P < P/2``, and adaptation runs
for ``n > 120``, i.e. ``i > 180``.

The seeker has no variant switches: where the reference implementation differs from the thesis
text it is either a tuning field (``reactive_reset``, ``freeze_rpm_on_reactive``,
``gate_both_directions``, ``limits``) or a building block passed in as
:class:`controller.seeker_parts.SeekerParts` (zero-filled window, ``>`` in the gate and the
reactive PI, the reference arithmetic of Eq. 13); the reproduction assembles them.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Any

from controller.constraints import AprioriLimits, ReactiveReset
from controller.formation_guard import GuardConfig
from controller.objectives import mse_mpa, rop_over_mse
from controller.penalties import TorqueOscillation, excess_factor
from controller.sample import Sample, SeekerState, Setpoint
from controller.saturation import sat
from controller.seeker_base import SeekerBase
from controller.seeker_checks import require_choice, require_positive, require_window_periods, window_samples
from controller.seeker_parts import PRODUCT_PARTS, SeekerParts

logger = logging.getLogger(__name__)

_WOB, _RPM, _T, _J = 0, 1, 2, 3


@dataclass(frozen=True)
class WobRpmSeekerConfig:
    """Tuning of :class:`WobRpmSeeker`; defaults are Article 3 Table 3 (units in the names)."""

    wob0_kg: float
    rpm0: float
    amplitude_wob_kg: float = 200.0
    amplitude_rpm: float = 2.0
    period_wob_s: float = 120.0
    period_rpm_s: float = 60.0
    #: gamma_wob, kg/s: maximal WOB adaptation rate (Eq. 11a).
    gain_wob_kg_s: float = 2.5
    #: gamma_rpm, rpm/s (Eq. 11b).
    gain_rpm_s: float = 0.02
    k_wob_mpa_per_kg: float = 0.001
    k_rpm_mpa_per_rpm: float = 0.05
    sigma_wob_mpa_per_kg: float = 0.002
    sigma_rpm_mpa_per_rpm: float = 0.1
    #: Nominal sample interval, s; sets the window length ``P_wob/dt`` in samples.
    dt_s: float = 1.0
    bit_diameter_in: float = 12.25
    rop_limit_m_h: float = math.inf
    rho: float = 0.1
    torque_limit_nm: float = math.inf
    safety_factor: float = 2.0
    kp_kg_per_nm: float = 0.05
    ki_kg_per_nm_s: float = 0.001
    reactive_reset: ReactiveReset = ReactiveReset.AFTER_RECOVERY
    #: Torque averaging for the reactive constraint, s (Eq. 17 says: filter noisy torque); 0 = raw torque.
    reactive_avg_s: float = 0.0
    freeze_rpm_on_reactive: bool = False
    limits: AprioriLimits = field(default_factory=AprioriLimits)
    #: Formation-change guard (controller.formation_guard); None = off (the articles' behaviour).
    formation_guard: GuardConfig | None = None
    #: Least-squares window in WOB periods (n >= 1).
    window_periods: int = 1
    #: Square waves: "half_open" (reference, no zeros) or "sgn_sin" (Article 3 Eq. 8 as written).
    square_wave: str = "half_open"
    #: Predictive gate blocks WOB changes in both directions (Article 3 Eq. 16 as in the reference).
    gate_both_directions: bool = False
    #: Objective: "mse" (Article 3, minimised) or "rop_over_mse" (thesis 5.2, maximised; retune
    #: k/sigma: its gradients are (m/h)/MPa per kg and per rpm).
    objective: str = "mse"
    #: Eq. 13-style penalty on torque above a margin (controller.penalties); inf = off.
    torque_margin_nm: float = math.inf
    torque_margin_rho: float = 0.1
    #: Eq. 13-style penalty on the torque oscillation amplitude (std over vibration_window_s); inf = off.
    vibration_limit_nm: float = math.inf
    vibration_rho: float = 0.1
    vibration_window_s: float = 5.0

    def __post_init__(self) -> None:
        require_positive(
            "WobRpmSeeker",
            self,
            ("period_wob_s", "period_rpm_s", "dt_s", "sigma_wob_mpa_per_kg", "sigma_rpm_mpa_per_rpm"),
        )
        require_window_periods("WobRpmSeeker", self.window_periods)
        require_choice("WobRpmSeeker", "objective", self.objective, ("mse", "rop_over_mse"))
        window_samples("WOB period", self.period_wob_s, self.dt_s)

    @property
    def wob_amplitude_kg(self) -> float:
        """WOB dither amplitude ``A_wob`` (the predictive gate's and the a-priori limits' margin)."""
        return self.amplitude_wob_kg

    @property
    def window_samples(self) -> int:
        """Least-squares window length: ``window_periods`` WOB periods, ``n*P_wob/dt`` samples."""
        return int(self.window_periods) * window_samples("WOB period", self.period_wob_s, self.dt_s)


class WobRpmSeeker(SeekerBase):
    """Constrained multivariable ES (Article 3): ``step(sample, dt) -> Setpoint``; see the module docstring."""

    X_COLUMNS = (_WOB, _RPM)
    T_COLUMN = _T
    J_COLUMN = _J

    def __init__(self, config: WobRpmSeekerConfig, parts: SeekerParts = PRODUCT_PARTS) -> None:
        super().__init__(config, parts)
        self.config: WobRpmSeekerConfig = config
        #: Whether the objective is maximised (ROP/MSE) or minimised (MSE).
        self.MAXIMISE = config.objective == "rop_over_mse"
        self._sq_wob = self._square_wave(config.amplitude_wob_kg, config.period_wob_s)
        self._sq_rpm = self._square_wave(config.amplitude_rpm, config.period_rpm_s)
        self.reset()

    # --- presets -------------------------------------------------------------------------------
    @classmethod
    def article3(
        cls, wob0: float = 8000.0, rpm0: float = 60.0, *, parts: SeekerParts = PRODUCT_PARTS, **overrides: Any
    ) -> WobRpmSeeker:
        """Article 3 Table 3 tuning (12 1/4 in bit, dt = 1 s), the thesis-text variant.

        Keyword overrides are :class:`WobRpmSeekerConfig` fields, e.g. ``torque_limit_nm=10000``,
        ``rop_limit_m_h=20``, ``limits=AprioriLimits(wob_max_kg=20000)``; ``parts`` swaps building
        blocks (the models.md Section 1 reproduction:
        ``controller.reproduce.reference_seeker.reference_article3_seeker``).
        """
        # Article 3 Eq. 16: the predictive gate stops WOB adaptation in both directions.
        base = WobRpmSeekerConfig(wob0_kg=wob0, rpm0=rpm0, gate_both_directions=True)
        return cls._preset(base, overrides, parts)

    # --- public API ----------------------------------------------------------------------------
    def reset(self, wob0: float | None = None, rpm0: float | None = None) -> None:
        """Empty the windows and restart the excitation at the given (or configured) bases."""
        c = self.config
        self.wob0 = float(c.wob0_kg if wob0 is None else wob0)
        self.rpm0 = float(c.rpm0 if rpm0 is None else rpm0)
        self._vibration = TorqueOscillation(int(round(c.vibration_window_s / c.dt_s)))
        self._reset_learning()

    def objective(self, sample: Sample) -> float:
        """``J`` of this sample: MSE (Eq. 6) with the ROP-limit modification (Eq. 13); ``inf`` if ROP <= 0."""
        c = self.config
        mse = mse_mpa(sample.wob, sample.rpm, sample.torque, sample.rop, self._area_mm2)
        if not math.isfinite(mse):
            return mse
        limited = self.parts.rop_limit(mse, sample.rop, c.rop_limit_m_h, c.rho)
        penalty = excess_factor(sample.torque, c.torque_margin_nm, c.torque_margin_rho) * excess_factor(
            self._vibration.std_nm, c.vibration_limit_nm, c.vibration_rho)
        if c.objective == "rop_over_mse":
            return rop_over_mse(sample.rop, limited) / penalty
        return limited * penalty

    def observe(self, sample: Sample, dt: float) -> None:
        """Record a sample into the windows without exciting or adapting (ramp-up, reference i = 1..60)."""
        self._check_dt(dt)
        self._vibration.push(sample.torque)
        j = self.objective(sample)
        if not math.isfinite(j):
            self._reject(sample, "observe")
            return
        self._window.push((sample.wob, sample.rpm, sample.torque, j))
        self._torque_avg.push(sample.torque)
        self._state = replace(self._state, objective=j, t_avg=self._window.mean(_T))

    def step(self, sample: Sample, dt: float) -> Setpoint:
        """Record ``sample`` (measured ``dt`` s after the previous call), adapt, and return the next setpoint."""
        c = self.config
        self._begin_step(dt)
        self._vibration.push(sample.torque)
        j = self.objective(sample)
        valid = self._record((sample.wob, sample.rpm, sample.torque, j))
        if not valid:
            self._reject(sample, "step")
        t_avg = self._window.mean(_T)
        adapt_wob = adapt_rpm = 0.0
        adapting = valid and self._fit()
        if adapting:
            # Descent on the minimised quantity: J itself, or -J for a maximised objective.
            sg = -1.0 if self.MAXIMISE else 1.0
            g_wob, g_rpm = sg * self._g_j[0], sg * self._g_j[1]
            adapt_wob = sat(g_wob - c.k_wob_mpa_per_kg, c.sigma_wob_mpa_per_kg) * c.gain_wob_kg_s * dt
            adapt_rpm = sat(g_rpm - c.k_rpm_mpa_per_rpm, c.sigma_rpm_mpa_per_rpm) * c.gain_rpm_s * dt
        # Adaptation is subtracted (descent on J): adapt_wob < 0 means the WOB base increases.
        predictive, lam = self._constrain(adapt_wob < 0.0, t_avg, sample.torque, dt)
        if predictive or self._reactive.active:
            adapt_wob = 0.0
        if self._reactive.active and c.freeze_rpm_on_reactive:
            adapt_rpm = 0.0
        limited_wob = -c.limits.allow_wob(self.wob0, c.amplitude_wob_kg, -adapt_wob)
        limited_rpm = -c.limits.allow_rpm(self.rpm0, c.amplitude_rpm, -adapt_rpm)
        apriori = limited_wob != adapt_wob or limited_rpm != adapt_rpm
        adapt_wob, adapt_rpm = limited_wob, limited_rpm
        self.wob0 = c.limits.clamp_wob(self.wob0 - (adapt_wob + lam))
        self.rpm0 = c.limits.clamp_rpm(self.rpm0 - adapt_rpm)
        d_wob = self._sq_wob(self._tau_s)
        d_rpm = self._sq_rpm(self._tau_s)
        wob_sp = c.limits.clamp_wob(self.wob0 + d_wob)
        rpm_sp = c.limits.clamp_rpm(self.rpm0 + d_rpm)
        self._state = SeekerState(
            steps=self._steps,
            objective=j,
            g_wob=self._g_j[0],
            g_rpm=self._g_j[1],
            g_torque=self._g_t,
            t_avg=t_avg,
            adapt_wob=-adapt_wob,
            adapt_rpm=-adapt_rpm,
            penalty_kg=lam,
            psi_nm=self._reactive.psi_nm,
            excitation_wob=d_wob,
            excitation_rpm=d_rpm,
            adapting=adapting,
            predictive_active=predictive,
            reactive_active=self._reactive.active,
            rop_limit_active=sample.rop > c.rop_limit_m_h,
            apriori_active=apriori,
            rejected_samples=self._rejected,
        )
        return Setpoint(wob=wob_sp, rpm=rpm_sp, wob0=self.wob0, rpm0=self.rpm0)

    # --- internals -----------------------------------------------------------------------------
    def _reject(self, sample: Sample, where: str) -> None:
        self._rejected += 1
        level = logging.WARNING if self._rejected == 1 else logging.DEBUG
        logger.log(level, "%s: objective undefined for %s, sample dropped (%d so far)", where, sample, self._rejected)
