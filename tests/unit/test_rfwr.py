"""RFWR fits a known 1-D function, creates and prunes fields by its rules, adapts D as rfwr.m."""

from collections.abc import Callable

import numpy as np

from devices.learners.rfwr import Rfwr, RfwrParams


def _train(params: RfwrParams, n: int = 3000) -> Rfwr:
    rng = np.random.default_rng(0)
    learner = Rfwr(params)
    for x in rng.uniform(-2.0, 2.0, n):
        learner.update(np.array([x]), np.array([x, 1.0]), np.sin(2 * x) + 0.02 * rng.normal())
    return learner


def _train_unit(
    f: Callable[[float], float], n: int, *, rate: float, x_scale: float = 1.0, y_scale: float = 1.0
) -> Rfwr:
    """RFWR on y = f(u) + noise, u uniform in [-1, 1], given as x_dep = x_scale·u, y_scale·y."""
    rng = np.random.default_rng(0)
    params = RfwrParams(
        n_features=2,
        n_dep=1,
        init_d=(25.0 / x_scale**2,),
        metric_rate=rate,
        input_scale=(x_scale,),
        output_scale=y_scale,
    )
    learner = Rfwr(params)
    for u in rng.uniform(-1.0, 1.0, n):
        y = y_scale * (f(u) + 0.02 * rng.normal())
        learner.update(np.array([x_scale * u]), np.array([u, 1.0]), y)
    return learner


def test_fits_sine_within_tolerance() -> None:
    learner = _train(RfwrParams(n_features=2, n_dep=1, init_d=(25.0,), metric_rate=1e-3))
    snap = learner.snapshot()
    xs = np.linspace(-1.8, 1.8, 50)
    pred = np.array([snap.predict(np.array([x]), np.array([x, 1.0])) for x in xs])
    assert np.sqrt(np.mean((pred - np.sin(2 * xs)) ** 2)) < 0.08


def test_creates_field_where_none_is_active_and_prunes_overlap() -> None:
    learner = Rfwr(RfwrParams(n_features=2, n_dep=1, init_d=(100.0,)))
    learner.update(np.array([0.0]), np.array([0.0, 1.0]), 0.0)
    learner.update(np.array([0.01]), np.array([0.01, 1.0]), 0.0)  # w ≈ 0.995 > w_gen
    assert learner.n_fields == 1
    learner.update(np.array([1.0]), np.array([1.0, 1.0]), 0.0)  # w ≈ e^-50 < w_gen
    assert learner.n_fields == 2 and learner.created == 2
    # A third field created right next to the first by hand overlaps it above w_prune: pruned.
    learner._create(np.array([0.02]))
    learner.update(np.array([0.01]), np.array([0.01, 1.0]), 0.0)
    assert learner.pruned == 1 and learner.n_fields == 2


# The distance-metric gradient of [45] against finite differences of the batch cost it descends:
# J(M) = Σ w_i e_cv,i² / Σ w_i + γ D², with e_cv,i the exact leave-one-out residual of the
# weighted least-squares fit (prior P0 = init_p·I) and D = M². With no forgetting, and the memory
# traces W, E, H, R holding the other samples' statistics at the final fit, the incremental
# dJ1/dw_k of [45] is exact, so each sample's step is one term of dJ/dM.
_C, _INIT_P = 0.0, 100.0
_RNG = np.random.default_rng(1)
_XS = _RNG.uniform(-0.6, 0.6, 40)
_YS = np.sin(3.0 * _XS) + 0.05 * _RNG.normal(size=_XS.size)
_FEATURES = np.column_stack([_XS, np.ones_like(_XS)])


def _batch_fit(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    p = np.linalg.inv(np.eye(2) / _INIT_P + (_FEATURES * w[:, None]).T @ _FEATURES)
    beta = p @ (_FEATURES * w[:, None]).T @ _YS
    residual = _YS - _FEATURES @ beta
    h = w * np.einsum("ij,jk,ik->i", _FEATURES, p, _FEATURES)
    return p, beta, residual, h


def _fit_cost(w: np.ndarray) -> float:
    """J1: the weighted mean squared leave-one-out residual."""
    _, _, residual, h = _batch_fit(w)
    return float(np.sum(w * (residual / (1.0 - h)) ** 2) / w.sum())


def _batch_cost(m: float, penalty: float) -> float:
    return _fit_cost(np.exp(-0.5 * m**2 * (_XS - _C) ** 2)) + penalty * m**4


def _learner_gradient(m: float, k: int, penalty: float) -> float:
    """dJ/dM of one update of sample k, read off the step M → M − α·dJ/dM."""
    rate = 1.0e-3
    w = np.exp(-0.5 * m**2 * (_XS - _C) ** 2)
    _, _, residual, h = _batch_fit(w)
    e_cv = residual / (1.0 - h)
    others = np.where(np.arange(_XS.size) != k, w, 0.0)
    params = RfwrParams(
        n_features=2,
        n_dep=1,
        init_d=(m**2,),
        metric_rate=rate,
        penalty=penalty,
        init_p=_INIT_P,
        forgetting_init=1.0,
        forgetting_final=1.0,
    )
    learner = Rfwr(params)
    learner._create(np.array([_C]))
    learner._p[0], learner._beta[0] = _batch_fit(others)[:2]
    traces = learner._traces
    traces["W"][0] = others.sum()
    traces["E"][0] = np.sum(others * e_cv**2)
    # Σ w e² chosen to equal Σ w e_cv² after this sample (e = the full fit's residual): rfwr.m's
    # transient multiplier is then 1 and the step is the bare gradient.
    traces["E2"][0] = traces["E"][0] + w[k] * (e_cv[k] ** 2 - residual[k] ** 2)
    traces["H"][0] = ((others * e_cv / (1.0 - h))[:, None] * _FEATURES).sum(axis=0)
    traces["R"][0] = np.einsum("i,ij,ik->jk", others**2 * e_cv**2 / (1.0 - h), _FEATURES, _FEATURES)
    learner._update_fields(np.array([0]), w[k : k + 1], _XS[k : k + 1], _FEATURES[k], _YS[k])
    return float((m - learner._m[0, 0]) / rate)


def test_metric_gradient_matches_finite_differences() -> None:
    m, penalty, eps = float(np.sqrt(20.0)), 1.0e-3, 1.0e-6
    # Per sample: the fit term dJ1/dw_k · dw_k/dM (the penalty is spread as w_k/W over samples).
    for k in (0, 5, 17, 33):
        w = np.exp(-0.5 * m**2 * (_XS - _C) ** 2)
        plus, minus = w.copy(), w.copy()
        plus[k] += eps
        minus[k] -= eps
        dj1_dw = (_fit_cost(plus) - _fit_cost(minus)) / (2 * eps)
        dw_dm = -w[k] * m * (_XS[k] - _C) ** 2
        np.testing.assert_allclose(_learner_gradient(m, k, 0.0), dj1_dw * dw_dm, rtol=1e-6)
    # Summed over the data, the steps are the whole gradient of J, penalty included.
    total = sum(_learner_gradient(m, k, penalty) for k in range(_XS.size))
    finite = (_batch_cost(m + eps, penalty) - _batch_cost(m - eps, penalty)) / (2 * eps)
    np.testing.assert_allclose(total, finite, rtol=1e-6)


def test_metric_narrows_fields_on_curvature_at_schaals_rate() -> None:
    # α = 250, γ = 1e-7 (rfwr.m) on unit-range data: the leave-one-out cost narrows the fields
    # of a curved function (a line fits only a short stretch of sin 5u) and slightly widens
    # those of a straight line (more data, same bias). At the old rate 2e-4 D stayed put.
    curved = _train_unit(lambda u: np.sin(5.0 * u), 2000, rate=250.0).snapshot().metrics / 25.0
    straight = _train_unit(lambda u: u, 2000, rate=250.0).snapshot().metrics / 25.0
    assert np.median(curved) > 2.0
    assert np.all(straight < 1.0)


def test_metric_step_is_unit_free() -> None:
    # With input_scale and output_scale matching the data's units, the normalised metric
    # D·input_scale² follows the same path: α and γ mean what they mean in rfwr.m.
    unit = _train_unit(lambda u: np.sin(5.0 * u), 600, rate=250.0)
    scaled = _train_unit(lambda u: np.sin(5.0 * u), 600, rate=250.0, x_scale=0.3, y_scale=7.0)
    np.testing.assert_allclose(scaled.snapshot().metrics * 0.3**2, unit.snapshot().metrics)


def test_oversized_metric_rate_halves_until_steps_fit() -> None:
    # rfwr.m's safeguard: a step over 10 % of |M| halves the field's rate and is skipped, so
    # even α = 1e7 ends with bounded fields, each at a rate halved many times.
    learner = _train_unit(lambda u: np.sin(5.0 * u), 600, rate=1.0e7)
    assert np.all(learner._rate < 1.0e7 / 2**10)
    assert np.all(
        (learner.snapshot().metrics > 0.3 * 25.0) & (learner.snapshot().metrics < 10 * 25.0)
    )
