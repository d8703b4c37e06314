"""Gaussian radial-basis-function networks for adaptive, assist-as-needed control.

Two kinds of basis, both returning the vector g of eq. 9 of seed 002:

* `SpatialGrid`: Gaussians on an evenly spaced Cartesian grid, g_i = exp(-|x - mu_i|^2 / 2 sigma^2)
  (eq. 8 of seed 002, eq. 3 of seed 001). A Gaussian of a squared distance is a product over the
  axes, so g is the outer product of one short exponential vector per axis: an 8 x 5 x 3 grid
  costs 16 exponentials, not 120.
* `TimeGrid`: Gaussians evenly spaced in time over one cycle of period T (eq. 9 of seed 001),
  with the cyclic overlap of eq. 10 of seed 001 at both ends of the cycle.

`values` is the general, batched evaluation. A 1 kHz controller calls `evaluator()` once and
then the returned function every tick: it writes g into a buffer it owns (no allocation), a
handful of numpy calls instead of a few dozen.

The regressor of eq. 2 / eq. 10 of seed 002 is Y = blockdiag(g^T, ..., g^T) (n x np). We store the
amplitude vector a (np) as a matrix A (n x p) whose rows are the per-axis blocks, so that
Y a = A g, Y Y^T = (g^T g) I and Y^T (Y Y^T)^-1 Y a is the rank-one g (A g)^T / (g^T g), with no
matrix inverse. Every function accepts leading batch dimensions (`...`), so one call can advance
a whole parameter sweep.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = [
    "SpatialGrid",
    "TimeGrid",
    "adaptive_update",
    "block_regressor",
    "feedforward",
    "min_norm_correction",
]


class SpatialGrid:
    """Gaussians on a Cartesian grid: `axes[k]` are the centre coordinates along axis k (m)."""

    __slots__ = ("_inv_two_sigma2", "_padded", "_shape", "axes", "centres_m", "n_basis", "sigma_m")

    def __init__(self, axes: tuple[np.ndarray, ...], sigma_m: float) -> None:
        if sigma_m <= 0.0:
            raise ValueError(f"sigma_m must be > 0, got {sigma_m}")
        self.axes = tuple(np.asarray(a, dtype=float) for a in axes)
        self.sigma_m = float(sigma_m)
        self._inv_two_sigma2 = 1.0 / (2.0 * sigma_m * sigma_m)
        self._shape = tuple(len(a) for a in self.axes)
        self.n_basis = math.prod(self._shape)
        mesh = np.meshgrid(*self.axes, indexing="ij")
        self.centres_m = np.stack([m.ravel() for m in mesh], axis=1)
        # Centres padded with +inf to one (axes x longest) array: one exp call per point, the
        # padding giving exp(-inf) = 0 (the single-point fast path of `values`).
        self._padded = np.full((len(self.axes), max(self._shape)), np.inf)
        for k, centres in enumerate(self.axes):
            self._padded[k, : len(centres)] = centres

    @classmethod
    def even(
        cls, lower_m: tuple[float, ...], counts: tuple[int, ...], spacing_m: float, sigma_m: float
    ) -> SpatialGrid:
        """`counts[k]` centres from `lower_m[k]`, `spacing_m` apart along each axis."""
        axes = tuple(lo + spacing_m * np.arange(n) for lo, n in zip(lower_m, counts, strict=True))
        return cls(axes, sigma_m)

    def values(self, point_m: np.ndarray, sigma_m: np.ndarray | float | None = None) -> np.ndarray:
        """g(x) of eq. 8 of seed 002, shape (..., n_basis), C order of `centres_m`.

        `sigma_m` overrides the grid's width, broadcast against the batch dims of `point_m`.
        """
        if sigma_m is None and point_m.ndim == 1:
            return self._values_at(point_m)
        scale = self._inv_two_sigma2 if sigma_m is None else 0.5 / np.square(sigma_m)
        scale = np.asarray(scale)[..., None]
        g = None
        for k, centres in enumerate(self.axes):
            factor = np.exp(-np.square(point_m[..., k, None] - centres) * scale)
            g = (
                factor
                if g is None
                else (g[..., :, None] * factor[..., None, :]).reshape(*factor.shape[:-1], -1)
            )
        return g

    def _values_at(self, point_m: np.ndarray) -> np.ndarray:
        factors = np.exp(np.square(point_m[:, None] - self._padded) * -self._inv_two_sigma2)
        g = factors[0, : self._shape[0]]
        for k in range(1, len(self._shape)):
            g = np.multiply.outer(g, factors[k, : self._shape[k]])
        return g.ravel()

    def evaluator(self) -> Callable[[np.ndarray], np.ndarray]:
        """A function point_m -> g(point_m) for one point, equal to `values` to rounding.

        The returned array is the evaluator's own buffer, overwritten by its next call. The
        8 + 5 + 3 one-dimensional exponentials (and the 15-element product of the last axes) are
        cheaper as Python floats than as numpy calls; one broadcast multiply forms the rest.
        """
        scale = -self._inv_two_sigma2
        centres = [a.tolist() for a in self.axes]
        axes = list(enumerate(centres))
        head = np.empty((len(centres[0]), 1))
        tail = np.empty((1, math.prod(self._shape[1:])))
        out = np.empty((head.shape[0], tail.shape[1]))
        flat, head_flat, tail_flat = out.reshape(-1), head.reshape(-1), tail.reshape(-1)
        exp = math.exp

        def g_of(point_m: np.ndarray) -> np.ndarray:
            p = point_m.tolist()
            factors = [[exp(scale * (p[k] - c) * (p[k] - c)) for c in cs] for k, cs in axes]
            head_flat[:] = factors[0]
            if len(factors) == 1:
                return head_flat
            product = factors[-1]
            for factor in reversed(factors[1:-1]):
                product = [u * v for u in factor for v in product]
            tail_flat[:] = product
            np.multiply(head, tail, out=out)
            return flat

        return g_of


class TimeGrid:
    """Gaussians at `count` instants evenly spaced over [0, period_s] (eq. 9 of seed 001).

    `overlap` is alpha of eq. 10 of seed 001 (0 <= alpha <= 0.5): strictly within alpha T of an
    end of the cycle each Gaussian is added to its copy one period away, so the first and the
    last amplitudes blend across the cycle boundary. Times are taken modulo the period.

    Seed 001's "49 equally spaced points in the time interval [0, 5 s]" puts a centre at 0 and
    one at T, which eq. 10 turns into the same Gaussian twice over: at the boundary g^T g is
    1.56-1.75 times its mid-cycle value (sigma 1-0.75 of the spacing), so a load is learnt
    that much faster there, and one amplitude of the pair is redundant. We keep the paper's
    grid.
    """

    __slots__ = ("centres_s", "n_basis", "overlap", "period_s", "sigma_s")

    def __init__(self, *, period_s: float, count: int, sigma_s: float, overlap: float) -> None:
        if not 0.0 <= overlap <= 0.5:
            raise ValueError(f"overlap (alpha of eq. 10) must be in [0, 0.5], got {overlap}")
        if period_s <= 0.0 or sigma_s <= 0.0 or count < 2:
            raise ValueError(
                f"need period_s > 0, sigma_s > 0, count >= 2; got {period_s}, {sigma_s}, {count}"
            )
        self.period_s = float(period_s)
        self.sigma_s = float(sigma_s)
        self.overlap = float(overlap)
        self.centres_s = np.linspace(0.0, period_s, count)
        self.n_basis = count

    @property
    def spacing_s(self) -> float:
        """Time between neighbouring centres."""
        return self.period_s / (self.n_basis - 1)

    def values(self, time_s: np.ndarray | float, sigma_s: np.ndarray | float | None = None):
        """g~(t) of eq. 10 of seed 001, shape (..., n_basis)."""
        period = self.period_s
        t = np.mod(np.asarray(time_s, dtype=float), period)[..., None]
        sigma = np.asarray(self.sigma_s if sigma_s is None else sigma_s)[..., None]
        scale = 0.5 / np.square(sigma)
        g = np.exp(-np.square(t - self.centres_s) * scale)
        edge = self.overlap * period
        early = np.where(t < edge, np.exp(-np.square(t + period - self.centres_s) * scale), 0.0)
        late = np.where(
            t > period - edge, np.exp(-np.square(t - period - self.centres_s) * scale), 0.0
        )
        return g + early + late

    def evaluator(self) -> Callable[[float], np.ndarray]:
        """A function time_s -> g~(time_s) for one instant, equal to `values`.

        The returned array is the evaluator's own buffer, overwritten by its next call.
        """
        period, centres = self.period_s, self.centres_s
        edge, scale = self.overlap * period, -0.5 / (self.sigma_s * self.sigma_s)
        g, extra = np.empty_like(centres), np.empty_like(centres)

        def gaussians(t: float, out: np.ndarray) -> np.ndarray:
            np.subtract(centres, t, out=out)
            np.multiply(out, out, out=out)
            np.multiply(out, scale, out=out)
            return np.exp(out, out=out)

        def g_of(time_s: float) -> np.ndarray:
            t = float(time_s) % period
            gaussians(t, g)
            # eq. 10 of seed 001: the copy one period away near either end of the cycle
            if t < edge:
                np.add(g, gaussians(t + period, extra), out=g)
            if t > period - edge:
                np.add(g, gaussians(t - period, extra), out=g)
            return g

        return g_of


def block_regressor(g: np.ndarray, n_axes: int) -> np.ndarray:
    """The n x (n p) regressor Y of eq. 2 / eq. 10 of seed 002 (for checks; control uses A g)."""
    return np.kron(np.eye(n_axes), g[None, :])


def feedforward(amplitudes: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Y a = A g, the learned feedforward force (..., n) of eq. 1 of seed 002."""
    if g.ndim == 1:
        return amplitudes @ g
    return (amplitudes @ g[..., :, None])[..., 0]


def adaptive_update(
    amplitudes: np.ndarray,
    g: np.ndarray,
    ff: np.ndarray,
    sliding: np.ndarray,
    *,
    decay: float | np.ndarray,
    gamma_dt: float | np.ndarray,
) -> None:
    """Advance A by one period of eq. 15 of seed 002, in place.

    The forgetting term -(1/tau) Y^T (Y Y^T)^-1 Y a is applied exactly over the period
    (`decay` = 1 - exp(-dt / tau), 0 for tau = infinity), so with zero error the force A g at a
    fixed point decays as exp(-t / tau) whatever the step; the error term -Gamma^-1 Y^T s is an
    Euler step (`gamma_dt` = gamma dt with Gamma^-1 = gamma I). `ff` must be A g before the update.
    """
    if g.ndim == 1:
        gg = float(np.dot(g, g))
        coeff = ff * (decay / gg if gg > 0.0 else 0.0) + sliding * gamma_dt
        amplitudes -= np.multiply.outer(coeff, g)
        return
    coeff = (
        np.asarray(decay)[..., None] * _per_gg(ff, g) + np.asarray(gamma_dt)[..., None] * sliding
    )
    amplitudes -= coeff[..., :, None] * g[..., None, :]


def _per_gg(force: np.ndarray, g: np.ndarray) -> np.ndarray:
    """force / (g^T g), 0 where g has underflowed to 0 (far outside a grid: no force there)."""
    gg = np.sum(g * g, axis=-1, keepdims=True)
    return np.divide(
        force, gg, out=np.zeros(np.broadcast_shapes(force.shape, gg.shape)), where=gg > 0.0
    )


def min_norm_correction(old: np.ndarray, new: np.ndarray, g: np.ndarray) -> np.ndarray:
    """a_corr of eq. 8 of seed 001 for the switch old -> new, as an (..., n, p) matrix.

    F_corr = Y a_old - Y a_new (eq. 7); a_corr = Y^T (Y Y^T)^-1 F_corr is the minimum-norm
    amplitude change that makes Y (a_new + a_corr) = Y a_old, so the force is continuous.
    """
    f_corr = feedforward(old, g) - feedforward(new, g)
    return _per_gg(f_corr, g)[..., :, None] * g[..., None, :]
