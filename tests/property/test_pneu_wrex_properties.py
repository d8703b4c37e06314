"""Invariants of the RBF regressor, the forgetting law and the safety supervisor."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.learners.rbf import adaptive_update, feedforward
from devices.pneu_wrex.control import AdaptiveParams
from devices.pneu_wrex.safety import SafetyLimits, SafetySupervisor
from gym_core.errors import SafetyError

_PARAMS = AdaptiveParams()
coord = st.floats(-1.0, 1.0, allow_nan=False)


@given(coord, coord, coord)
def test_regressor_rows_are_nonnegative_and_bounded(x, y, z):
    g = _PARAMS.grid.values(np.array([x, y, z]))
    assert (g >= 0.0).all() and (g <= 1.0).all()
    # sum of squares is at most the infinite-lattice value at a node (product of axis sums)
    assert g @ g <= 1.3595**3 + 1e-9


@settings(max_examples=30)
@given(st.floats(0.5, 100.0), st.integers(0, 2**31 - 1))
def test_with_finite_tau_and_zero_error_amplitudes_decay_monotonically(tau, seed):
    params = AdaptiveParams(tau_s=tau)
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 120))
    g = params.grid.values(rng.uniform([-0.45, 0.1, -0.35], [0.25, 0.5, -0.15]))
    norms = []
    for _ in range(50):
        adaptive_update(a, g, feedforward(a, g), np.zeros(3), decay=params.decay, gamma_dt=0.0)
        norms.append(np.linalg.norm(a))
    assert all(b <= a_ + 1e-12 for a_, b in itertools.pairwise(norms))


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3))
def test_commands_leaving_the_supervisor_never_exceed_the_cap(command):
    supervisor = SafetySupervisor(SafetyLimits(force_cap_n=60.0), np.array([[-1, 1]] * 3, float))
    try:
        out = supervisor.check(np.zeros(9), np.array(command))
    except SafetyError as err:  # a controller fault: no force at all, not a clipped one
        assert err.reason == "controller_fault" and not all(map(math.isfinite, command))
    else:
        assert all(map(math.isfinite, command)) and np.abs(out).max() <= 60.0


@given(st.integers(0, 8))
def test_a_nan_reading_trips_the_supervisor(channel):
    supervisor = SafetySupervisor(SafetyLimits(force_cap_n=60.0), np.array([[-1, 1]] * 3, float))
    measurement = np.zeros(9)
    measurement[channel] = math.nan
    with pytest.raises(SafetyError):
        supervisor.check(measurement, np.zeros(3))
