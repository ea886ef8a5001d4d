"""Zero-order Sugeno fuzzy approximator on the sliding variable s (paper eq. 17-20).

One input per DOF, s_i, so the rule base stays small (Bessa & Barreto). The R
triangular sets have uniformly spaced centres c_0 < … < c_{R-1} over
[-s_range, s_range]; each triangle reaches zero at its neighbours' centres, and
the two outer sets are shoulders (membership 1 beyond the outermost centre).
Such a partition is a partition of unity: the firing strengths already sum to
1, so the normalised strengths Ω_r = ω_r / Σω equal ω_r, and at most two
rules fire at once. The output is ĥ(s) = Ω(s)ᵀ Θ̂.

The hot path never builds the full Ω vector: :meth:`FuzzyPartition.locate`
gives, per DOF, the index k of the left firing rule and the weight a of the
right one, so that Ω_k = 1 − a, Ω_{k+1} = a, and ĥ = (1−a) Θ̂_k + a Θ̂_{k+1}.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


class FuzzyPartition:
    """Uniform triangular partition of s for ``n_dof`` DOF with ``n_sets`` rules each."""

    def __init__(self, s_range: FloatArray | tuple[float, ...], n_sets: int = 13) -> None:
        self.s_range = np.asarray(s_range, dtype=float).copy()
        if self.s_range.ndim != 1 or np.any(self.s_range <= 0.0):
            raise ValueError("s_range must be a 1-D array of positive half-widths")
        if n_sets < 3:
            raise ValueError("n_sets must be >= 3")
        self.n_dof = self.s_range.size
        self.n_sets = n_sets
        self._step = 2.0 * self.s_range / (n_sets - 1)  # distance between centres
        self._inv_step = 1.0 / self._step
        self._rows = np.arange(self.n_dof)
        self._x = np.empty(self.n_dof)
        self._kf = np.empty(self.n_dof)

    @property
    def centres(self) -> FloatArray:
        """Rule centres, shape (n_dof, n_sets), same unit as s."""
        return -self.s_range[:, None] + self._step[:, None] * np.arange(self.n_sets)[None, :]

    def locate(self, s: FloatArray, k_out: IntArray, a_out: FloatArray) -> None:
        """Left firing rule index k (0 … R−2) and right weight a ∈ [0, 1], per DOF.

        ``s`` must be finite; values beyond the universe fire the outer rule only.
        """
        x = self._x
        np.add(s, self.s_range, out=x)
        np.multiply(x, self._inv_step, out=x)
        np.clip(x, 0.0, self.n_sets - 1.0, out=x)
        kf = self._kf
        np.floor(x, out=kf)
        np.minimum(kf, self.n_sets - 2.0, out=kf)
        np.subtract(x, kf, out=a_out)
        k_out[:] = kf

    def weights(self, s: FloatArray) -> FloatArray:
        """Normalised firing strengths Ω(s), shape (n_dof, n_sets); rows sum to 1."""
        k = np.empty(self.n_dof, dtype=np.intp)
        a = np.empty(self.n_dof)
        self.locate(np.asarray(s, dtype=float), k, a)
        w = np.zeros((self.n_dof, self.n_sets))
        w[self._rows, k] = 1.0 - a
        w[self._rows, k + 1] += a
        return w

    def evaluate(self, theta: FloatArray, k: IntArray, a: FloatArray, out: FloatArray) -> None:
        """ĥ = Ωᵀ Θ̂ per DOF from a :meth:`locate` result; ``theta`` is (n_dof, n_sets)."""
        r = self._rows
        np.multiply(theta[r, k], 1.0 - a, out=out)
        out += theta[r, k + 1] * a

    def update(self, theta: FloatArray, k: IntArray, a: FloatArray, delta: FloatArray) -> None:
        """Θ̂ += Ω · delta per DOF (the adaptation laws' increment over one step)."""
        r = self._rows
        theta[r, k] += delta * (1.0 - a)
        theta[r, k + 1] += delta * a


@njit(cache=True)
def locate_scalar(s: float, s_range: float, n_sets: int) -> tuple[int, float]:
    """Numba kernel of :meth:`FuzzyPartition.locate` for one DOF: (k, a)."""
    x = (s + s_range) * (n_sets - 1) / (2.0 * s_range)
    if x < 0.0:
        x = 0.0
    elif x > n_sets - 1.0:
        x = n_sets - 1.0
    k = int(math.floor(x))  # noqa: RUF046 (numba: keep the int explicit)
    if k > n_sets - 2:
        k = n_sets - 2
    return k, x - k
