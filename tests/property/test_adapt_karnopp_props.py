"""The Karnopp model's fast path (β̄ blended once per angle) equals eq. 1 / eq. 6 term by term."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.adapt_wrist.karnopp import TaskModel, karnopp_features
from devices.learners.rfwr import RfwrSnapshot

_RNG = np.random.default_rng(4)
_FIELDS = RfwrSnapshot(
    np.linspace(-2.0, 0.0, 6)[:, None], np.full((6, 1), 40.0), _RNG.normal(size=(6, 7))
)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-2.5, 0.5),
    st.floats(-5.0, 5.0),
    st.floats(0.1, 4.0),
    st.booleans(),
    st.booleans(),
)
def test_blend_path_matches_prediction(angle, velocity, diff, stiffness, viscous) -> None:
    model = TaskModel(
        _FIELDS, inertia_kg_m2=0.004, band_rad_s=0.05, stiffness=stiffness, viscous=viscous
    )
    x = karnopp_features(angle, velocity, 0.05, stiffness=stiffness, viscous=viscous)
    expected = _FIELDS.predict(np.array([angle]), x, diff)
    assert np.isclose(model._torque(model._blend(angle, diff), angle, velocity), expected)
    assert np.isclose(model.torque_nm(angle, velocity, diff), expected)
