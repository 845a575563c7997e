"""Sliding-window least squares in O(1) per sample (thesis Eq. 3.8, Article 1 Eq. 6/9, Article 3 Eq. 9/14).

:class:`SlidingMoments` keeps one ring buffer of ``k`` columns (e.g. WOB, RPM, T, J) and running sums
of the *centred* columns and of all their cross products. Any regression of one column on some
others over the window is then a tiny normal-equation solve on those sums, whatever the window
length (2000 samples on the lab rig). Numerical care:

* centring: sums are kept of ``z - c`` with an offset ``c`` near the window mean, so that WOB of
  13000 +- 200 kg does not lose digits to cancellation in ``sum(x^2) - sum(x)^2 / n``;
* refresh: every ``window`` pushes the sums are recomputed exactly from the buffer (numpy) and the
  offsets re-centred on the current mean, so rounding from add/remove never accumulates beyond one
  window.

:func:`naive_lstsq` is the reference (``numpy.linalg.lstsq`` over the whole window) used in tests and
benchmarks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class SlidingMoments:
    """Ring buffer of ``n_columns`` values with running centred first and second moments.

    With ``prefill_zeros`` the window starts full of zeros (the reference Article 3 procedure does
    this); otherwise it starts empty and grows to ``window`` samples.
    """

    #: Collinearity threshold (relative determinant / pivot) below which a regression is degenerate.
    DEGENERATE_RTOL = 1e-12
    #: Regressor variance, relative to its squared mean, below which it is constant (no excitation).
    #: Rounding of centred data leaves ~1e-32 relative, real excitation of 1 ppm gives 1e-12.
    CONSTANT_RTOL = 1e-24

    def __init__(self, n_columns: int, window: int, *, prefill_zeros: bool = False) -> None:
        if n_columns < 1:
            raise ValueError(f"SlidingMoments needs at least 1 column, but got {n_columns}")
        if window < 2:
            raise ValueError(f"SlidingMoments window must be >= 2 samples, but got {window}")
        self._k = n_columns
        self._window = window
        self._buf: list[tuple[float, ...]] = [(0.0,) * n_columns] * window
        self._head = 0  # index of the oldest sample once full
        self._count = window if prefill_zeros else 0
        self._pushes_since_refresh = 0
        self._offset = [0.0] * n_columns
        self._s1 = [0.0] * n_columns
        self._s2 = [[0.0] * n_columns for _ in range(n_columns)]

    @property
    def window(self) -> int:
        """Capacity in samples."""
        return self._window

    @property
    def count(self) -> int:
        """Number of samples currently in the window (zeros of a prefilled window count)."""
        return self._count

    @property
    def full(self) -> bool:
        return self._count == self._window

    def push(self, row: Sequence[float]) -> None:
        """Add one sample (one value per column), dropping the oldest when the window is full."""
        if len(row) != self._k:
            raise ValueError(f"SlidingMoments row must have {self._k} values, but got {len(row)}")
        new = tuple(float(v) for v in row)
        k = self._k
        off = self._offset
        s1 = self._s1
        s2 = self._s2
        if self._count == self._window:
            old = self._buf[self._head]
            do = [old[j] - off[j] for j in range(k)]
            for j in range(k):
                s1[j] -= do[j]
                row_j = s2[j]
                for m in range(j, k):
                    row_j[m] -= do[j] * do[m]
            self._buf[self._head] = new
            self._head = (self._head + 1) % self._window
        else:
            self._buf[(self._head + self._count) % self._window] = new
            self._count += 1
        dn = [new[j] - off[j] for j in range(k)]
        for j in range(k):
            s1[j] += dn[j]
            row_j = s2[j]
            for m in range(j, k):
                row_j[m] += dn[j] * dn[m]
        self._pushes_since_refresh += 1
        if self._pushes_since_refresh >= self._window:
            self.refresh()

    def values(self) -> np.ndarray:
        """The window's samples, oldest first, as a ``(count, n_columns)`` array."""
        if self._count == self._window:
            rows = self._buf[self._head :] + self._buf[: self._head]
        else:
            rows = self._buf[self._head : self._head + self._count]
        return np.asarray(rows, dtype=float).reshape(len(rows), self._k)

    def refresh(self) -> None:
        """Recompute the sums exactly from the buffer, re-centred on the window mean."""
        self._pushes_since_refresh = 0
        if self._count == 0:
            return
        data = self.values()
        offset = data.mean(axis=0)
        z = data - offset
        self._offset = [float(v) for v in offset]
        self._s1 = [float(v) for v in z.sum(axis=0)]
        cross = z.T @ z
        self._s2 = [[float(cross[j, m]) for m in range(self._k)] for j in range(self._k)]

    def mean(self, column: int) -> float:
        """Mean of one column over the window (zeros of a prefilled window included)."""
        if self._count == 0:
            return float("nan")
        return self._offset[column] + self._s1[column] / self._count

    def _centred_cov(self, a: int, b: int) -> float:
        """``sum((z_a - mean_a)(z_b - mean_b))`` from the running sums."""
        j, m = (a, b) if a <= b else (b, a)
        return self._s2[j][m] - self._s1[a] * self._s1[b] / self._count

    def slopes(self, y_column: int, x_columns: Sequence[int]) -> list[float] | None:
        """Least-squares slopes of ``y`` on ``[1, x...]`` over the window, or None if degenerate.

        The intercept is not returned (the seekers never use it: it absorbs sensor bias).
        """
        n = len(x_columns)
        if self._count < n + 1:
            return None
        cov = [[self._centred_cov(a, b) for b in x_columns] for a in x_columns]
        for i, a in enumerate(x_columns):
            # A regressor that does not vary (relative to its magnitude) carries no gradient information.
            mean_a = self.mean(a)
            if not cov[i][i] > self.CONSTANT_RTOL * self._count * (mean_a * mean_a + 1e-300):
                return None
        rhs = [self._centred_cov(a, y_column) for a in x_columns]
        return _solve_spd(cov, rhs, self.DEGENERATE_RTOL)


def _solve_spd(a: list[list[float]], b: list[float], rtol: float) -> list[float] | None:
    """Solve a small symmetric positive (semi)definite system by Gaussian elimination, None if singular."""
    n = len(b)
    if n == 1:
        if not a[0][0] > 0.0:
            return None
        return [b[0] / a[0][0]]
    if n == 2:
        a00, a01, a11 = a[0][0], a[0][1], a[1][1]
        det = a00 * a11 - a01 * a01
        if a00 <= 0.0 or a11 <= 0.0 or not det > rtol * a00 * a11:
            return None
        return [(b[0] * a11 - a01 * b[1]) / det, (a00 * b[1] - a01 * b[0]) / det]
    m = [row[:] + [b[i]] for i, row in enumerate(a)]
    scale = max(abs(m[i][i]) for i in range(n))
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        if abs(m[pivot][col]) <= rtol * scale:
            return None
        m[col], m[pivot] = m[pivot], m[col]
        for r in range(col + 1, n):
            f = m[r][col] / m[col][col]
            for c in range(col, n + 1):
                m[r][c] -= f * m[col][c]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        x[r] = (m[r][n] - sum(m[r][c] * x[c] for c in range(r + 1, n))) / m[r][r]
    return x


def naive_lstsq(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Reference solve: slopes of ``y`` on ``[1, x]`` by ``numpy.linalg.lstsq`` over the whole window.

    ``x`` is ``(n,)`` or ``(n, p)``; returns the ``p`` slopes (intercept dropped).
    """
    x2 = np.asarray(x, dtype=float)
    if x2.ndim == 1:
        x2 = x2[:, None]
    design = np.column_stack([np.ones(len(x2)), x2])
    coef, *_ = np.linalg.lstsq(design, np.asarray(y, dtype=float), rcond=None)
    return coef[1:]
