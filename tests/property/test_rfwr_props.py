"""RFWR weights lie in [0, 1] and predictions stay finite anywhere."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.learners.rfwr import Rfwr, RfwrParams

_LEARNER = Rfwr(RfwrParams(n_features=2, n_dep=1, init_d=(10.0,)))
for _x in np.linspace(-1, 1, 60):
    _LEARNER.update(np.array([_x]), np.array([_x, 1.0]), float(_x**2))
_SNAP = _LEARNER.snapshot()


@settings(max_examples=200)
@given(st.floats(-1e3, 1e3))
def test_weights_bounded_and_prediction_finite(x: float) -> None:
    w = _SNAP.weights(np.array([x]))
    assert np.all((w >= 0.0) & (w <= 1.0))
    assert np.isfinite(_SNAP.predict(np.array([x]), np.array([x, 1.0])))
