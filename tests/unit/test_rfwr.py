"""RFWR fits a known 1-D function and creates and prunes fields by its rules."""

import numpy as np

from devices.learners.rfwr import Rfwr, RfwrParams


def _train(params: RfwrParams, n: int = 3000) -> Rfwr:
    rng = np.random.default_rng(0)
    learner = Rfwr(params)
    for x in rng.uniform(-2.0, 2.0, n):
        learner.update(np.array([x]), np.array([x, 1.0]), np.sin(2 * x) + 0.02 * rng.normal())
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
