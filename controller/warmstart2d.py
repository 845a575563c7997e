"""Two-dimensional warm start for the WOB+RPM seeker: a sequential trust-region step test.

Article 3's MSE optimum depends on RPM through the dysfunction zones, so a WOB staircase at a
fixed RPM (a coordinate fit) lands far from it. :class:`TrustRegionTest` steps WOB *and* RPM:

1. **design** - hold the centre and the four points ``centre +- (dW, 0)``, ``centre +- (0, dR)``
   (``dW, dR`` = the config's ``step_kg``, ``rpm_step`` times the trust radius), each for ``hold_s``,
   averaging the objective over the last ``hold_s - settle_s`` (actuators and filters settle first);
2. **model** - least squares of a quadratic surface ``J(WOB, RPM)`` (a plane with < 6 points,
   separable with 6-7, with the cross term from 8) on the points within two radii of the centre
   (at least the six nearest), in coordinates scaled by the radius;
3. **move** - the model's minimum over the trust box ``centre +- (dW, dR)`` (a 21 x 21 grid, so
   curvature of any sign is handled), inside the a-priori limits and below the WOB ceiling, is
   held next. If the refitted local model prefers it to the centre (with fewer than six points:
   if it measured better than the mean of the centre's holds) it becomes the centre (the radius
   doubles when the move reached the box edge, up to ``2x``), else the radius halves; a model
   minimum at the centre itself halves the radius too;
4. stop when the radius falls below ``1/4`` (the first time for a centre held only once, the
   centre is held again and the radius reset to 1/2: one lucky noisy reading does not end the
   test), after ``max_points`` points, or when a measured torque reaches the limit (that point is
   dropped, WOB capped at the highest WOB held without a violation, and the test goes on below).
   The result is the held point with the best mean objective: measured, never extrapolated (a
   model minimum at the end of a test can sit in a dysfunction zone the points never saw).

Torque safety: a point whose torque, extrapolated linearly in WOB from the measured points,
reaches ``torque_fraction`` of the limit is never held. Pure: counts ``dt``; no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Largest trust radius, in multiples of the configured steps.
MAX_RADIUS = 2.0
#: Smallest trust radius: below it the test ends.
MIN_RADIUS = 0.25
#: Points within this many radii of the centre (per axis) enter the model.
FIT_RADII = 2.0
#: Fewest points the model is fitted on.
MIN_FIT = 6
_GRID = np.linspace(-1.0, 1.0, 21)


@dataclass(frozen=True)
class Box:
    """Where the test may go: WOB and RPM ranges (setpoints, without the seeker's dither room)."""

    wob_lo_kg: float
    wob_hi_kg: float
    rpm_lo: float
    rpm_hi: float


@dataclass(frozen=True)
class Point:
    """One held point: setpoints, mean objective and mean torque over its averaging time."""

    wob_kg: float
    rpm: float
    objective: float
    torque_nm: float


class TrustRegionTest:
    """``step(j, torque_nm, dt) -> (wob, rpm) | None``: the setpoints to hold next, None when done."""

    def __init__(self, *, step_kg: float, step_rpm: float, hold_s: float, settle_s: float, max_points: int,
                 torque_fraction: float, torque_limit_nm: float, maximise: bool, centre: tuple[float, float],
                 box: Box) -> None:
        self._steps = (float(step_kg), float(step_rpm))
        self._hold_s, self._settle_s = hold_s, settle_s
        self._max_points = max_points
        self._torque_cap_nm = torque_fraction * torque_limit_nm
        self._torque_limit_nm = torque_limit_nm
        self._sign = -1.0 if maximise else 1.0  # the test minimises sign * J
        self._box = box
        self._wob_ceiling_kg = box.wob_hi_kg
        self.points: list[Point] = []
        self.centre = self._clip(*centre)
        self.radius = 1.0
        self.result: tuple[float, float] | None = None
        self.stop_reason = ""
        cw, cr = self.centre
        dw, dr = self._steps
        self._queue: list[tuple[float, float]] = [self.centre, (cw + dw, cr), (cw, cr + dr), (cw - dw, cr),
                                                  (cw, cr - dr)]
        self._initial = True
        self._target: tuple[float, float] | None = None
        self._t = 0.0
        self._acc: list[tuple[float, float]] = []
        self._model: np.ndarray | None = None
        self._next()

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def target(self) -> tuple[float, float]:
        """The setpoints being held (the result once done)."""
        return self.result if self.result is not None else self._target  # type: ignore[return-value]

    def step(self, j: float, torque_nm: float, dt: float) -> tuple[float, float] | None:
        if self.done:
            return None
        if torque_nm >= self._torque_limit_nm:
            # This point drives into the limit: drop it, keep below its WOB, shrink and go on.
            w, _ = self._target  # type: ignore[misc]
            # Above the highest WOB held without a violation nothing is known to be safe.
            safe = [p.wob_kg for p in self.points if p.wob_kg < w]
            self._wob_ceiling_kg = min(self._wob_ceiling_kg, max(safe) if safe else w - self._steps[0])
            self._acc.clear()
            self._queue = [q for q in self._queue if q[0] < self._wob_ceiling_kg]
            if not self._initial:
                self.radius *= 0.5
            self.stop_reason = "torque limit reached at a point"
            return self._advance()
        self._t += dt
        if self._t > self._settle_s and math.isfinite(j):
            self._acc.append((j, torque_nm))
        if self._t < self._hold_s - 1e-9:
            return self._target
        if self._acc:
            jm, tm = (float(np.mean([a[k] for a in self._acc])) for k in (0, 1))
            self.points.append(Point(self._target[0], self._target[1], jm, tm))  # type: ignore[index]
            if not self._initial and (self.points[-1].wob_kg, self.points[-1].rpm) != self.centre:
                self._judge(self.points[-1])
        self._acc.clear()
        return self._advance()

    # --- internals -----------------------------------------------------------------------------
    def _advance(self) -> tuple[float, float] | None:
        if len(self.points) >= self._max_points:
            return self._finish("point count")
        if self._initial and not self._queue:
            self._initial = False
        if not self._initial:
            cand = self._candidate() if self.radius >= MIN_RADIUS - 1e-9 else None
            if cand is None:
                if self._centre_holds() >= 2:
                    return self._finish("trust radius below its minimum (converged)")
                # Converged on one hold only: hold the centre again (a noisy lucky reading would
                # otherwise end the test early) and give the moves a second, smaller chance.
                cand = self.centre
                self.radius = 0.5
            self._queue = [cand]
        self._next()
        return self._target

    def _next(self) -> None:
        while self._queue:
            q = self._queue.pop(0)
            if self._feasible(*q):
                self._target = q
                self._t = 0.0
                return
        # Nothing queued is feasible: the design's end (or a lowered ceiling); move on from the model.
        self._initial = False
        cand = self._candidate()
        self._target = cand if cand is not None else self.centre
        self._t = 0.0

    def _judge(self, new: Point) -> None:
        """Accept the move when the refitted local model (or, without one, the measurement) prefers it."""
        model = self._fit()
        if model is not None and len(self.points) >= MIN_FIT:
            better = self._predict(model, new.wob_kg, new.rpm) < self._predict(model, *self.centre)
        else:
            better = self._sign * new.objective < self._sign * self._centre_objective()
        if better:
            u = self._scaled(new.wob_kg, new.rpm)
            on_edge = max(abs(u[0]), abs(u[1])) > 0.95
            self.centre = (new.wob_kg, new.rpm)
            if on_edge:
                self.radius = min(2.0 * self.radius, MAX_RADIUS)
        else:
            self.radius *= 0.5

    def _centre_holds(self) -> int:
        return sum(1 for p in self.points if (p.wob_kg, p.rpm) == self.centre)

    def _centre_objective(self) -> float:
        held = [p.objective for p in self.points if (p.wob_kg, p.rpm) == self.centre]
        return float(np.mean(held)) if held else math.inf * self._sign

    def _candidate(self) -> tuple[float, float] | None:
        """Minimum of the model (or the best point's neighbourhood without one) in the trust box."""
        model = self._fit()
        best: tuple[float, float] | None = None
        best_v = math.inf
        for gu in _GRID:
            for gv in _GRID:
                w = self.centre[0] + gu * self.radius * self._steps[0]
                r = self.centre[1] + gv * self.radius * self._steps[1]
                if not self._feasible(w, r):
                    continue
                v = self._predict(model, w, r) if model is not None else abs(gu) + abs(gv)
                if v < best_v:
                    best, best_v = (float(w), float(r)), v
        if best is not None and model is not None:
            u = self._scaled(*best)
            if max(abs(u[0]), abs(u[1])) < 0.1:  # the model says: the centre is the optimum
                self.radius *= 0.5
                return self._candidate() if self.radius >= MIN_RADIUS - 1e-9 else None
        return best

    def _feasible(self, w: float, r: float) -> bool:
        b = self._box
        if not (b.wob_lo_kg - 1e-9 <= w <= min(b.wob_hi_kg, self._wob_ceiling_kg) + 1e-9):
            return False
        if not (b.rpm_lo - 1e-9 <= r <= b.rpm_hi + 1e-9):
            return False
        return not (math.isfinite(self._torque_cap_nm) and self._projected_torque_nm(w) >= self._torque_cap_nm)

    def _projected_torque_nm(self, w: float) -> float:
        """Torque at WOB ``w``: linear in WOB through the measured points (through 0 with one point)."""
        if not self.points:
            return 0.0
        ws = np.array([p.wob_kg for p in self.points])
        ts = np.array([p.torque_nm for p in self.points])
        if np.ptp(ws) < 1e-6:
            slope = ts.mean() / ws.mean() if ws.mean() > 0 else 0.0
            return float(ts.mean() + max(slope, 0.0) * (w - ws.mean()))
        slope, icpt = np.polyfit(ws, ts, 1)
        return float(max(slope, 0.0) * w + icpt) if slope > 0 else float(ts.max())

    def _scaled(self, w: float, r: float) -> tuple[float, float]:
        s = self.radius
        return ((w - self.centre[0]) / (s * self._steps[0]), (r - self.centre[1]) / (s * self._steps[1]))

    def _fit(self) -> np.ndarray | None:
        """Quadratic model coefficients in the centre's scaled coordinates, or None (too few points)."""
        dist = [max(map(abs, self._scaled(p.wob_kg, p.rpm))) for p in self.points]
        order = sorted(range(len(self.points)), key=dist.__getitem__)
        # The points within FIT_RADII, but at least the MIN_FIT nearest (the centre may have moved far).
        near = [self.points[i] for i in order if dist[i] <= FIT_RADII + 1e-9 or order.index(i) < MIN_FIT]
        if len(near) < 3:
            self._model = None
            return None
        uv = np.array([self._scaled(p.wob_kg, p.rpm) for p in near])
        y = self._sign * np.array([p.objective for p in near])
        u, v = uv[:, 0], uv[:, 1]
        # As many terms as the points carry: a plane, then the separable quadratic, then the cross term.
        cols = [np.ones_like(u), u, v]
        if len(near) >= 6:
            cols += [u * u, v * v]
        if len(near) >= 8:
            cols.append(u * v)
        a = np.column_stack(cols)
        coef, _, rank, _ = np.linalg.lstsq(a, y, rcond=None)
        if rank < a.shape[1]:
            self._model = None
            return None
        self._model = np.concatenate([coef, np.zeros(6 - len(coef))])
        return self._model

    def _predict(self, model: np.ndarray | None, w: float, r: float) -> float:
        if model is None:
            return math.inf
        u, v = self._scaled(w, r)
        return float(model @ np.array([1.0, u, v, u * u, v * v, u * v]))

    def _finish(self, reason: str) -> None:
        self.stop_reason = reason if not self.stop_reason.startswith("torque") else f"{self.stop_reason}; {reason}"
        self.result = self.best_point() or self.centre
        return None

    def best_point(self) -> tuple[float, float] | None:
        """The held point with the best mean objective (repeated holds of a point averaged)."""
        means: dict[tuple[float, float], list[float]] = {}
        for p in self.points:
            means.setdefault((p.wob_kg, p.rpm), []).append(p.objective)
        if not means:
            return None
        return min(means, key=lambda k: self._sign * float(np.mean(means[k])))

    def _clip(self, w: float, r: float) -> tuple[float, float]:
        b = self._box
        return (min(max(w, b.wob_lo_kg), b.wob_hi_kg), min(max(r, b.rpm_lo), b.rpm_hi))
