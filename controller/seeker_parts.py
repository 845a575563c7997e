"""The building blocks a seeker is assembled from, as injectable factories; the defaults are the product's.

A seeker builds its least-squares window, predictive gate, reactive PI and (WOB+RPM) the Eq. (13)
ROP-limit rule through one :class:`SeekerParts`. The product uses the thesis-text blocks. A
reproduction that must match another implementation's arithmetic bit for bit passes its own
parts (``controller.reproduce.reference_seeker`` does for models.md Section 1), so the algorithm
carries no switches for variants it does not run.

Every factory is called positionally with the seeker's tuning, e.g.
``gate(torque_limit_nm, amplitude_kg, safety_factor, only_increases)``; ``functools.partial`` of
the block's class with its own keyword options (``strict=True``, ``prefill_zeros=True``) is the
usual way to make another one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller.constraints import PredictiveGate, ReactivePI, ReactiveReset
from controller.lsq import SlidingMoments
from controller.objectives import rop_limit_mse

#: ``(n_columns, window_samples) -> SlidingMoments``: the window a (re)started seeker learns in.
WindowFactory = Callable[[int, int], SlidingMoments]
#: ``(torque_limit_nm, amplitude_kg, safety_factor, only_increases) -> PredictiveGate``.
GateFactory = Callable[[float, float, float, bool], PredictiveGate]
#: ``(torque_limit_nm, kp_kg_per_nm, ki_kg_per_nm_s, reset) -> ReactivePI``.
ReactiveFactory = Callable[[float, float, float, ReactiveReset], ReactivePI]
#: ``(mse_mpa, rop_m_h, rop_limit_m_h, rho) -> J``: Eq. (13), the ROP-limited MSE (WOB+RPM seeker).
RopLimitRule = Callable[[float, float, float, float], float]


@dataclass(frozen=True)
class SeekerParts:
    """Which concrete blocks a seeker uses; ``SeekerParts()`` is the product (thesis text)."""

    #: Start window (an empty one); the formation guard's re-learning window is always empty.
    window: WindowFactory = SlidingMoments
    #: Predictive constraint (``>=`` as in the text).
    gate: GateFactory = PredictiveGate
    #: Reactive constraint (``lambda = Kp*e + Ki*Psi*dt``, violated at ``T >= T_limit``).
    reactive: ReactiveFactory = ReactivePI
    #: Eq. (13) ``MSE*(1 + rho*max(0, ROP - ROP_lim)/ROP_lim)``.
    rop_limit: RopLimitRule = rop_limit_mse


#: The product's parts (thesis text).
PRODUCT_PARTS = SeekerParts()
