"""Receptive field weighted regression (RFWR), Schaal and Atkeson 1998 (reference [45] of seed 000).

Prediction, eq. 1-2 of seed 000: y = Σ w_k y_k / Σ w_k with y_k = x̃ᵀβ_k and Gaussian weights
w_k = exp(-½ (x_dep - c_k)ᵀ D_k (x_dep - c_k)). The regression features x̃ (here: the modified
Karnopp features of eq. 3-5 of seed 000, with a trailing 1) and the dependency inputs x_dep (here:
the angle) are given separately, so any local linear basis fits in.

Learning is incremental and uses only local information, as in [45]:
* each receptive field updates β_k by weighted recursive least squares with a forgetting factor
  λ annealed towards `forgetting_final` (its inverse covariance P_k);
* a new receptive field is created at x_dep when no field is activated above `w_gen`;
* when two fields are both activated above `w_prune`, the one with the larger distance metric
  (the narrower one) is pruned;
* the distance metric D_k = diag(M_k²) descends the gradient of the penalised leave-one-out
  cost J = Σ w e_cv² / W + γ Σ D², with the memory traces W, E, H, R of [45] approximating the
  leave-one-out error incrementally. The metric is diagonal (a choice [45] allows).

The metric step follows Schaal's reference implementation (rfwr.m, 2002):
* it works on normalised data, x_dep / input_scale and y / output_scale (rfwr.m's `norm` and
  `norm_out`), so that `metric_rate` α and `penalty` γ keep the meaning of [45]'s values
  (α = 250, γ = 1e-7 for data of about unit range) whatever the units of x_dep and y;
* it is damped by the transient multiplier (Σ w e² / Σ w e_cv²)⁴, e the residual after the
  β update: a new field's accumulated leave-one-out error still reflects its first poor fits,
  and until the two sums agree the gradient would mostly chase those;
* each field has its own rate, initially α; a step that would change an element of M by more
  than 10 % of max|M| halves that element's rate and is skipped.

Pure numpy; `Rfwr` holds the mutable learner, `RfwrSnapshot` an immutable copy for prediction.
Prediction over one input (the angle, the velocity, the torque: every model of seed 000) is
`blend_1d` / `predict_1d`, compiled (`devices.jit`): the control loop's kernels call them on a
snapshot's `packed` fields, and the snapshot's own methods call the same functions. They sum
as numpy does (`w.sum()` pairwise, `w @ β` and `β̄ @ x̃` through the BLAS numpy calls), so
predictions are the bits numpy gave: the Karnopp model's stick-slip turns a last-bit change in
β̄ into another trajectory (1e-15 on β̄ moved jar trials' range of motion by 1e-4, measured).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from devices.jit import blas_dot, blas_vector_matrix, compiled

__all__ = ["Rfwr", "RfwrParams", "RfwrSnapshot", "blend_1d", "pairwise_sum", "predict_1d"]

_ACTIVE_W = 1.0e-3  # fields below this activation are neither updated nor used


class RfwrParams(BaseModel):
    """Meta-parameters of RFWR (names after [45]).

    `init_d` is in units of x_dep⁻²; `metric_rate` (α) and `penalty` (γ) act on the normalised
    data x_dep / `input_scale` (default 1 per input) and y / `output_scale`, as in rfwr.m.

    The forgetting schedule (λ from 0.99 annealed towards 0.9999 at rate 0.999) and `init_p`
    are our values. They do not set the results: trained with a slower schedule (0.999 towards
    0.99999 at 0.9999) or with `init_p` = 1e10, the doorknob and jar models of seed 000 keep
    their field counts (10 and 9) and their held-out RMS moves by under 1.5 % (0.0225-0.0229
    and 0.0874-0.0877 N·m, measured 2026-12-17).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_features: int = Field(gt=0)
    n_dep: int = Field(gt=0)
    init_d: tuple[float, ...] = Field(min_length=1)
    w_gen: float = Field(0.1, gt=0.0, lt=1.0)
    w_prune: float = Field(0.9, gt=0.0, lt=1.0)
    init_p: float = Field(100.0, gt=0.0)
    forgetting_init: float = Field(0.99, gt=0.0, le=1.0)
    forgetting_final: float = Field(0.9999, gt=0.0, le=1.0)
    forgetting_anneal: float = Field(0.999, ge=0.0, lt=1.0)
    metric_rate: float = Field(0.0, ge=0.0)
    penalty: float = Field(1.0e-7, ge=0.0)
    input_scale: tuple[float, ...] | None = None
    output_scale: float = Field(1.0, gt=0.0)
    max_fields: int = Field(200, gt=0)


@compiled
def _block_sum(a: np.ndarray, start: int, n: int) -> float:
    # numpy's `pairwise_sum` on at most 128 values: eight running sums, then a pairwise tree.
    if n < 8:
        total = 0.0
        for i in range(start, start + n):
            total += a[i]
        return total
    r = a[start : start + 8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += a[start + i + j]
        i += 8
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for k in range(i, n):
        total += a[start + k]
    return total


@compiled
def pairwise_sum(a: np.ndarray) -> float:
    """Σ a in numpy's order (`np.add.reduce` on a contiguous array).

    numpy halves a run longer than 128 (the first half a multiple of 8) and adds the halves'
    sums; the same tree is walked here with a stack (compiled code cannot be cached recursive).
    """
    if a.shape[0] <= 128:
        return _block_sum(a, 0, a.shape[0])
    todo = np.empty((128, 3), dtype=np.int64)  # start, length, halves already pushed
    todo[0, 0], todo[0, 1], todo[0, 2] = 0, a.shape[0], 0
    sums, pending, done = np.empty(128), 1, 0
    while pending:
        start, n, split = todo[pending - 1]
        pending -= 1
        if n <= 128:
            sums[done] = _block_sum(a, start, n)
            done += 1
        elif split:
            done -= 1
            sums[done - 1] += sums[done]
        else:
            half = n // 2 - (n // 2) % 8
            todo[pending] = start, n, 1
            todo[pending + 1] = start + half, n - half, 0
            todo[pending + 2] = start, half, 0
            pending += 3
    return sums[0]


@compiled
def blend_1d(x: float, fields: np.ndarray, out: np.ndarray) -> None:
    """β̄ = Σ w_k β_k / Σ w_k at the one input `x` (eq. 1-2 of seed 000), written into `out`.

    `fields` is `RfwrSnapshot.packed`: the n × p matrix β (rows β_k, C order), then the n
    centres c_k, then the n values −½ D_k; p is the length of `out`.
    """
    p = out.shape[0]
    n = fields.shape[0] // (p + 2)
    centres, slopes = fields[n * p : n * p + n], fields[n * p + n :]
    w = np.empty(n)
    for k in range(n):
        d = x - centres[k]
        w[k] = math.exp(d * d * slopes[k])
    total = pairwise_sum(w)
    if total < 1.0e-12:
        # Far outside every field: the nearest field extrapolates (keeps y finite).
        nearest = 0
        for k in range(1, n):
            if abs(x - centres[k]) < abs(x - centres[nearest]):
                nearest = k
        out[:] = fields[nearest * p : nearest * p + p]
        return
    blas_vector_matrix(w, fields, out)  # w @ β: β is the head of `fields`
    for j in range(p):
        out[j] /= total


@compiled
def predict_1d(x: float, fields: np.ndarray, features: np.ndarray) -> float:
    """y = x̃ᵀβ̄ of eq. 1 at the one input `x`, for `features` x̃ (`RfwrSnapshot.packed` fields)."""
    blend = np.empty(features.shape[0])
    blend_1d(x, fields, blend)
    return blas_dot(blend, features)


class RfwrSnapshot:
    """Frozen receptive fields; `predict` is the cheap call of the control loop."""

    __slots__ = ("_half_d", "betas", "centres", "metrics", "packed")

    def __init__(self, centres: np.ndarray, metrics: np.ndarray, betas: np.ndarray) -> None:
        self.centres = np.array(centres, dtype=float)
        self.metrics = np.array(metrics, dtype=float)
        self.betas = np.array(betas, dtype=float)
        if self.centres.shape[0] == 0:
            raise ValueError("an RFWR snapshot needs at least one receptive field")
        self._half_d = 0.5 * self.metrics
        #: The 1-D case for `blend_1d`: β, the centres, −½ D (None for several inputs).
        self.packed = (
            np.concatenate([self.betas.ravel(), self.centres[:, 0], -self._half_d[:, 0]])
            if self.centres.shape[1] == 1
            else None
        )
        for array in (self.centres, self.metrics, self.betas, self._half_d, self.packed):
            if array is not None:
                array.setflags(write=False)

    @property
    def n_fields(self) -> int:
        """Number of receptive fields."""
        return self.centres.shape[0]

    def weights(self, x_dep: np.ndarray) -> np.ndarray:
        """Activation w_k of every field at `x_dep` (eq. 2 of seed 000), in [0, 1]."""
        diff = x_dep - self.centres
        return np.exp(-(diff * diff * self._half_d).sum(axis=1))

    def blend(self, x_dep: np.ndarray) -> np.ndarray:
        """β̄ = Σ w_k β_k / Σ w_k at `x_dep`, so that y of eq. 1 is x̃ᵀβ̄ for any features x̃.

        One call serves every feature vector at the same `x_dep` (the Karnopp model evaluates
        both band edges at one angle): the weights are computed once.
        """
        if self.packed is not None:
            out = np.empty(self.betas.shape[1])
            blend_1d(float(x_dep[0]), self.packed, out)
            return out
        w = self.weights(x_dep)
        total = float(w.sum())
        if total < 1.0e-12:
            # Far outside every field: the nearest field extrapolates (keeps y finite).
            return self.betas[int(np.argmin(np.abs(x_dep - self.centres).sum(axis=1)))]
        return (w @ self.betas) / total

    def predict(
        self, x_dep: np.ndarray, features: np.ndarray, scale: np.ndarray | float = 1.0
    ) -> float:
        """y of eq. 1 (eq. 6 of seed 000 with β_k multiplied element-wise by `scale`)."""
        scaled = np.asarray(features * scale, dtype=float)
        if self.packed is not None:
            return predict_1d(float(x_dep[0]), self.packed, scaled)
        return float(self.blend(x_dep) @ scaled)

    def to_json(self) -> dict:
        """Plain lists, for files and the patient history."""
        return {
            "centres": self.centres.tolist(),
            "metrics": self.metrics.tolist(),
            "betas": self.betas.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict) -> RfwrSnapshot:
        """Inverse of `to_json`."""
        return cls(
            np.asarray(data["centres"]), np.asarray(data["metrics"]), np.asarray(data["betas"])
        )


class Rfwr:
    """The incremental learner: `update` one sample at a time, `snapshot` to predict."""

    def __init__(self, params: RfwrParams) -> None:
        if len(params.init_d) != params.n_dep:
            raise ValueError(f"init_d must have n_dep={params.n_dep} values, got {params.init_d}")
        scale = params.input_scale or (1.0,) * params.n_dep
        if len(scale) != params.n_dep or min(scale) <= 0.0:
            raise ValueError(
                f"input_scale must have n_dep={params.n_dep} positive values, got {scale}"
            )
        self.params = params
        self._input_scale = np.asarray(scale, dtype=float)
        p, d = params.n_features, params.n_dep
        self._c = np.zeros((0, d))
        self._m = np.zeros((0, d))
        self._beta = np.zeros((0, p))
        self._p = np.zeros((0, p, p))
        self._traces = {
            "W": np.zeros(0),
            "E": np.zeros(0),
            "E2": np.zeros(0),
            "H": np.zeros((0, p)),
            "R": np.zeros((0, p, p)),
        }
        self._lambda = np.zeros(0)
        self._rate = np.zeros((0, d))
        self.created = 0
        self.pruned = 0

    @property
    def n_fields(self) -> int:
        """Number of receptive fields now."""
        return self._c.shape[0]

    def snapshot(self) -> RfwrSnapshot:
        """An immutable copy of the fields for prediction."""
        return RfwrSnapshot(self._c, self._m**2, self._beta)

    def update(self, x_dep: np.ndarray, features: np.ndarray, y: float) -> None:
        """Learn one sample: create, update and prune receptive fields (rules of [45])."""
        x_dep = np.asarray(x_dep, dtype=float)
        features = np.asarray(features, dtype=float)
        if not (np.isfinite(x_dep).all() and np.isfinite(features).all() and np.isfinite(y)):
            raise ValueError("RFWR sample must be finite")
        w = self.snapshot_weights(x_dep)
        if w.size == 0 or w.max() < self.params.w_gen:
            self._create(x_dep)
            w = self.snapshot_weights(x_dep)
        active = (w > _ACTIVE_W).nonzero()[0]
        self._update_fields(active, w[active], x_dep, features, float(y))
        self._prune(self.snapshot_weights(x_dep))

    def snapshot_weights(self, x_dep: np.ndarray) -> np.ndarray:
        """Activation of every current field at `x_dep`."""
        diff = x_dep - self._c
        return np.exp(-0.5 * np.einsum("kd,kd->k", diff * self._m**2, diff))

    def _create(self, x_dep: np.ndarray) -> None:
        if self.n_fields >= self.params.max_fields:
            return
        p = self.params.n_features
        # D starts at init_D, as in [45]; β starts at the nearest field's (a warm start, ours:
        # the new field predicts like its neighbour until its own data arrive).
        nearest = int(np.argmin(np.abs(self._c - x_dep).sum(axis=1))) if self.n_fields else None
        beta = self._beta[nearest] if nearest is not None else np.zeros(p)
        self._c = np.vstack([self._c, x_dep])
        self._m = np.vstack([self._m, np.sqrt(np.asarray(self.params.init_d))])
        self._beta = np.vstack([self._beta, beta])
        self._p = np.concatenate([self._p, (np.eye(p) * self.params.init_p)[None]])
        traces = self._traces
        traces["W"] = np.append(traces["W"], 1.0e-10)
        traces["E"] = np.append(traces["E"], 0.0)
        traces["E2"] = np.append(traces["E2"], 0.0)
        traces["H"] = np.vstack([traces["H"], np.zeros(p)])
        traces["R"] = np.concatenate([traces["R"], np.zeros((1, p, p))])
        self._lambda = np.append(self._lambda, self.params.forgetting_init)
        self._rate = np.vstack([self._rate, np.full(self.params.n_dep, self.params.metric_rate)])
        self.created += 1

    def _update_fields(
        self, idx: np.ndarray, w: np.ndarray, x_dep: np.ndarray, x: np.ndarray, y: float
    ) -> None:
        # Training calls this some 10⁵ times on a few fields each: every array is gathered from
        # the fields once and scattered back once (numpy's per-call cost is most of the time).
        prm, lam = self.params, self._lambda[idx]
        P, beta = self._p[idx], self._beta[idx]
        e_cv = y - beta @ x
        px = P @ x
        denom = lam / w + px @ x
        P = (P - np.einsum("ki,kj->kij", px, px) / denom[:, None, None]) / lam[:, None, None]
        px_new = P @ x
        beta = beta + (w * e_cv)[:, None] * px_new
        self._p[idx], self._beta[idx] = P, beta
        if prm.metric_rate > 0.0:
            self._update_metric(idx, w, x_dep, x, y, e_cv, px_new, lam, beta)
        self._lambda[idx] = prm.forgetting_anneal * lam + (1.0 - prm.forgetting_anneal) * (
            prm.forgetting_final
        )

    def _update_metric(self, idx, w, x_dep, x, y, e_cv, px, lam, beta) -> None:
        tr, prm = self._traces, self.params
        # Everything below is in rfwr.m's normalised units: errors / output_scale, and
        # x_dep / input_scale, so that M_n = M · input_scale. The features x need no scaling:
        # the leave-one-out error of a linear fit does not depend on their units.
        e_cv = e_cv / prm.output_scale
        e = (y - beta @ x) / prm.output_scale
        h = np.clip(w * (px @ x), 0.0, 0.99)
        e_cv2 = e_cv**2
        W = lam * tr["W"][idx] + w
        E = lam * tr["E"][idx] + w * e_cv2
        E2 = lam * tr["E2"][idx] + w * e**2
        tr["W"][idx], tr["E"][idx], tr["E2"][idx] = W, E, E2
        H, R = tr["H"][idx], tr["R"][idx]
        # rfwr.m's transient multiplier (Σ w e² / Σ w e_cv²)⁴: ≈ 0 while a young field's E is
        # dominated by its first poor fits, → 1 once its fit has settled.
        transient = (E2 / (E + 1.0e-10)) ** 4
        # dJ1/dw of the incremental leave-one-out cost of [45] (traces before this sample).
        dj_dw = (
            -E / W**2
            + (
                e_cv2
                - 2.0 * e * np.einsum("ki,ki->k", px, H)
                - 2.0 * np.einsum("ki,kij,kj->k", px, R, px)
            )
            / W
        )
        # rfwr.m damps the H and R traces by the same multiplier.
        damped = transient * w * e_cv / (1.0 - h)
        tr["H"][idx] = lam[:, None] * H + damped[:, None] * x
        tr["R"][idx] = lam[:, None, None] * R + (
            (damped * w * e_cv)[:, None, None] * np.outer(x, x)[None]
        )
        M = self._m[idx] * self._input_scale
        dx = (x_dep - self._c[idx]) / self._input_scale
        dw_dm = -(w[:, None]) * M * dx**2
        grad = dj_dw[:, None] * dw_dm + (w / W)[:, None] * 4.0 * prm.penalty * M**3
        rate = self._rate[idx]
        step = rate * transient[:, None] * grad
        # rfwr.m: a step of more than 10 % of max|M| halves that rate and is skipped. rfwr.m
        # tests only shrinking steps; growing ones are tested too, as otherwise a too-large rate
        # narrows a field to a spike before it halves (α = 1e7 on sin 5x: D went to 6e6·init_d).
        too_big = np.abs(step) > 0.1 * np.abs(M).max(axis=1, keepdims=True)
        if too_big.any():
            rate[too_big] *= 0.5
            step[too_big] = 0.0
            self._rate[idx] = rate
        self._m[idx] = (M - step) / self._input_scale

    def _prune(self, w: np.ndarray) -> None:
        hot = np.flatnonzero(w > self.params.w_prune)
        if hot.size < 2:
            return
        # Of two overlapping fields, the narrower (larger |D|) goes ([45]).
        dets = np.prod(self._m[hot] ** 2, axis=1)
        self._drop(int(hot[int(np.argmax(dets))]))
        self.pruned += 1

    def _drop(self, k: int) -> None:
        keep = np.arange(self.n_fields) != k
        self._c, self._m, self._beta, self._p = (
            self._c[keep],
            self._m[keep],
            self._beta[keep],
            self._p[keep],
        )
        self._lambda, self._rate = self._lambda[keep], self._rate[keep]
        self._traces = {name: value[keep] for name, value in self._traces.items()}
