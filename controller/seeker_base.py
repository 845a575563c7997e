"""The sequence both least-squares seekers share: preset, reset, record a sample, fit, constrain.

:class:`WobSeeker` (Articles 1-2) and :class:`WobRpmSeeker` (Article 3) differ in the objective,
the regressors and how adaptation becomes setpoints; the rest is one sequence, kept here:

* **preset** - ``replace(base, **overrides)``, an unknown option a :class:`ConfigError`;
* **reset** - empty window (from the injected :class:`SeekerParts`), fresh reactive PI, torque
  average and formation guard, step count and excitation clock at zero;
* **record** - a sample with a finite ``J`` passes the formation check and enters the window;
* **fit** - once the window since the first step is full (and the guard neither just dropped it
  nor suspects a change): slopes of ``J`` on the regressors and ``dT/dWOB`` on the measured WOB;
* **constrain** - the predictive gate on the intended WOB direction and the reactive PI on the
  averaged torque; either one stops WOB adaptation.

Window columns: the regressors of ``J`` first (WOB at 0), then ``T``, then ``J`` (the subclass
names them in ``X_COLUMNS``/``T_COLUMN``/``J_COLUMN``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, ClassVar, Protocol, TypeVar

from controller.constraints import ReactiveReset
from controller.estimators import MovingAverage
from controller.excitation import SquareWave
from controller.formation_guard import FormationGuard, GuardConfig, prediction_residual
from controller.lsq import SlidingMoments
from controller.objectives import bit_area_mm2
from controller.sample import SeekerState
from controller.seeker_checks import DtMonitor
from controller.seeker_parts import PRODUCT_PARTS, SeekerParts
from gateway.contract.errors import ConfigError

_S = TypeVar("_S", bound="SeekerBase")


class SeekerTuning(Protocol):
    """The config fields the shared sequence reads (both seekers' configs have them)."""

    @property
    def dt_s(self) -> float: ...
    @property
    def window_samples(self) -> int: ...
    @property
    def bit_diameter_in(self) -> float: ...
    @property
    def torque_limit_nm(self) -> float: ...
    @property
    def safety_factor(self) -> float: ...
    @property
    def gate_both_directions(self) -> bool: ...
    @property
    def kp_kg_per_nm(self) -> float: ...
    @property
    def ki_kg_per_nm_s(self) -> float: ...
    @property
    def reactive_reset(self) -> ReactiveReset: ...
    @property
    def reactive_avg_s(self) -> float: ...
    @property
    def formation_guard(self) -> GuardConfig | None: ...
    @property
    def square_wave(self) -> str: ...
    @property
    def wob_amplitude_kg(self) -> float: ...


class SeekerBase:
    """Shared state and sequence of the seekers; a subclass adds its objective, ``step`` and ``observe``."""

    #: Window columns regressed on (WOB first), of the torque, of the objective.
    X_COLUMNS: ClassVar[tuple[int, ...]]
    T_COLUMN: ClassVar[int]
    J_COLUMN: ClassVar[int]

    def __init__(self, config: Any, parts: SeekerParts) -> None:
        tuning: SeekerTuning = config
        self.config = config
        #: The building blocks (window, gate, reactive PI, Eq. 13); the product's unless a reproduction injects others.
        self.parts = parts
        self._dt_monitor = DtMonitor(tuning.dt_s, tuning.window_samples)
        self._area_mm2 = bit_area_mm2(tuning.bit_diameter_in)
        self._gate = parts.gate(
            tuning.torque_limit_nm, tuning.wob_amplitude_kg, tuning.safety_factor, not tuning.gate_both_directions
        )

    # --- preset --------------------------------------------------------------------------------
    @classmethod
    def _preset(cls: type[_S], base: Any, overrides: dict[str, Any], parts: SeekerParts = PRODUCT_PARTS) -> _S:
        """A seeker of ``base`` with config fields ``overrides`` replaced; an unknown field is a ConfigError."""
        try:
            return cls(replace(base, **overrides), parts)
        except TypeError as e:
            raise ConfigError(f"unknown {cls.__name__} option: {e}") from e

    def _square_wave(self, amplitude: float, period_s: float) -> SquareWave:
        try:
            return SquareWave(amplitude, period_s, self.config.square_wave)
        except ValueError as e:
            raise ConfigError(str(e)) from e

    # --- reset ---------------------------------------------------------------------------------
    def _reset_learning(self) -> None:
        """Empty window, fresh constraints and guard, excitation clock and counters at zero."""
        c: SeekerTuning = self.config
        n_columns = len(self.X_COLUMNS) + 2
        self._window = self.parts.window(n_columns, c.window_samples)
        self._reactive = self.parts.reactive(c.torque_limit_nm, c.kp_kg_per_nm, c.ki_kg_per_nm_s, c.reactive_reset)
        self._torque_avg = MovingAverage(max(1, int(round(c.reactive_avg_s / c.dt_s))))
        self._steps = 0
        self._tau_s = 0.0
        #: Latest gradient of J per regressor column, and of T on WOB (held while no fit is possible).
        self._g_j: tuple[float, ...] = (0.0,) * len(self.X_COLUMNS)
        self._g_t = 0.0
        self._state = SeekerState()
        self._rejected = 0
        self._guard = None if c.formation_guard is None else FormationGuard(c.formation_guard, c.window_samples)
        self._fitted = False  # a least-squares fit of the current window exists (the guard's reference)
        self._refill = 0  # samples still needed after the guard dropped the window
        self.formation_changes = 0

    @property
    def state(self) -> SeekerState:
        """Telemetry after the last call."""
        return self._state

    @property
    def window_samples(self) -> int:
        return self._window.window

    # --- per step ------------------------------------------------------------------------------
    def _check_dt(self, dt: float) -> None:
        self._dt_monitor.check(dt)

    def _begin_step(self, dt: float) -> None:
        """Validate ``dt``, count the step, advance the excitation clock."""
        self._check_dt(dt)
        self._steps += 1
        self._tau_s += dt

    def _record(self, row: Sequence[float]) -> bool:
        """Put a step's row into the window after the formation check; False (nothing kept) if ``J`` is undefined."""
        if not math.isfinite(row[self.J_COLUMN]):
            return False
        self._check_formation(row)
        self._window.push(row)
        self._refill = max(0, self._refill - 1)
        return True

    def _fit(self) -> bool:
        """Refit once the window since the first step is full and the guard is quiet; True if ``J``'s slopes are new."""
        if self._steps <= self._window.window or self._refill != 0:
            return False
        if self._guard is not None and self._guard.suspect:
            return False
        fit_j = self._window.slopes(self.J_COLUMN, self.X_COLUMNS)
        fit_t = self._window.slopes(self.T_COLUMN, (self.X_COLUMNS[0],))
        if fit_t is not None:
            self._g_t = fit_t[0]
        if fit_j is None:
            return False
        self._g_j = tuple(fit_j)
        self._fitted = True
        return True

    def _constrain(self, wob_increase: bool, t_avg_nm: float, torque_nm: float, dt: float) -> tuple[bool, float]:
        """Predictive gate on the intended WOB direction, reactive PI on the averaged torque: (gate fired, lambda).

        WOB adaptation stops when the gate fired or the reactive PI is active (``self._reactive.active``).
        """
        predictive = self._gate.blocks(t_avg_nm, self._g_t, wob_increase=wob_increase)
        lam = self._reactive.update(self._torque_avg.push(torque_nm), dt)
        return predictive, lam

    def _check_formation(self, row: Sequence[float]) -> None:
        """Formation-change guard: a step of the response drops the window and pauses adaptation."""
        if self._guard is None or not self._fitted:
            return
        r = prediction_residual(self._window, self.J_COLUMN, self.X_COLUMNS, self._g_j, row)
        if self._guard.update(r, self._window.mean(self.J_COLUMN)):
            self.formation_changes += 1
            # Logged under the seeker's own module, where operators look for it.
            logging.getLogger(type(self).__module__).info(
                "formation change detected at step %d (residual %.4g): window dropped, re-exciting", self._steps, r)
            # Always an empty window (whatever the parts' start window): the new rock's own samples only.
            self._window = SlidingMoments(len(self.X_COLUMNS) + 2, self.config.window_samples)
            self._refill = self.config.window_samples
            self._fitted = False
