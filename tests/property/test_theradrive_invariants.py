"""Invariants of the Theradrive limiter, field interpolation and adaptive clamping."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from devices.theradrive.adaptive import AdaptiveParams, adapt_step
from devices.theradrive.field import NODE_COUNT, stiffness_at
from devices.theradrive.limiter import LimiterParams, derived_limits_nm, limiter_torque_nm

_LOW, _HIGH = derived_limits_nm(LimiterParams())
settings = st.floats(min_value=_LOW, max_value=_HIGH)
stiffness = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
angles = st.floats(min_value=-4.0, max_value=4.0, allow_nan=False)


def _torque(theta: float, params: LimiterParams) -> float:
    return limiter_torque_nm(
        theta,
        preload_n=params.preload_n,
        a_m_per_rad2=params.cam_coefficient_m_per_rad2,
        k_n_per_m=params.spring_stiffness_n_per_m,
        max_rad=params.max_deflection_rad,
    )


@given(settings, st.floats(min_value=0.0, max_value=1.0), st.floats(min_value=0.0, max_value=1.0))
def test_limiter_torque_is_odd_and_monotone_below_max(setting: float, u: float, v: float) -> None:
    params = LimiterParams(torque_limit_nm=setting)
    small, large = sorted((u * params.max_deflection_rad, v * params.max_deflection_rad))
    assert _torque(-large, params) == -_torque(large, params)
    assert _torque(small, params) <= _torque(large, params)
    assert _torque(large, params) <= setting * (1.0 + 1e-9)


@given(settings, st.floats(min_value=1.0000001, max_value=100.0), st.booleans())
def test_limiter_torque_is_zero_beyond_max(setting: float, factor: float, negative: bool) -> None:
    params = LimiterParams(torque_limit_nm=setting)
    theta = params.max_deflection_rad * factor * (-1.0 if negative else 1.0)
    assert _torque(theta, params) == 0.0


@given(st.lists(stiffness, min_size=NODE_COUNT, max_size=NODE_COUNT), angles)
def test_interpolation_is_bounded_by_the_neighbouring_nodes(
    nodes: list[float], angle: float
) -> None:
    nodes_t = tuple(nodes)
    value = stiffness_at(nodes_t, angle)
    spacing = 2.0 * 3.141592653589793 / 16.0
    index = min(max(int((angle + 3.141592653589793) // spacing), 0), NODE_COUNT - 1)
    neighbours = nodes_t[index : index + 2]
    assert min(neighbours) - 1e-9 <= value <= max(neighbours) + 1e-9


@given(
    st.lists(st.floats(min_value=-40.0, max_value=0.0), min_size=NODE_COUNT, max_size=NODE_COUNT),
    st.lists(st.tuples(angles, st.floats(min_value=0.0, max_value=2.0)), max_size=50),
    st.booleans(),
)
def test_assist_only_never_yields_positive_stiffness(
    nodes: list[float], ticks: list[tuple[float, float]], position_dependent: bool
) -> None:
    params = AdaptiveParams(
        gain_nm_per_rad2_s=500.0, polarity="assist_only", position_dependent=position_dependent
    )
    state = tuple(nodes)
    for angle, rms in ticks:
        state = adapt_step(state, angle, rms, params)
        assert all(-40.0 <= k <= 0.0 for k in state)
