"""The Theradrive experiment's first-order fit gives, bit for bit, what the plain grid search did.

`fit_first_order` fits only the time constants that can win (`_fit_candidates`); the reference
below is the search it replaced, every τ of the grid fitted in turn.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.theradrive.experiment import fit_first_order


def _every_tau(time_s: np.ndarray, value: np.ndarray) -> tuple[float, float]:
    best = (math.inf, 0.0, 0.0)
    for tau in np.arange(1.0, 2000.0, 1.0):
        basis = 1.0 - np.exp(-time_s / tau)
        v_ss = float(basis @ value / (basis @ basis))
        residual = float(np.sum((value - v_ss * basis) ** 2))
        if residual < best[0]:
            best = (residual, float(tau), v_ss)
    return best[1], best[2]


def _rows(value: np.ndarray) -> np.ndarray:
    """Telemetry-like rows (time in column 0, the value in column 11) at 100 Hz."""
    rows = np.zeros((len(value), 14))
    rows[:, 0] = np.arange(len(value)) * 0.01
    rows[:, 11] = value
    return rows


def _cases() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    t = np.arange(6000) * 0.01
    return {
        "rise_with_noise": 2.0 * (1.0 - np.exp(-t / 17.0)) + rng.normal(0.0, 0.05, t.size),
        "assistive_drift": -0.004 * t + rng.normal(0.0, 0.02, t.size),
        "noise_only": rng.normal(0.0, 1.0, t.size),
        "zero": np.zeros(t.size),
        "with_nan": np.where(t > 30.0, np.nan, 1.0 - np.exp(-t / 5.0)),
    }


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("name", list(_cases()))
def test_the_fit_matches_the_full_grid_search_bit_for_bit(name: str) -> None:
    rows = _rows(_cases()[name])
    expected = _every_tau(rows[:, 0], rows[:, 11])
    got = fit_first_order(rows[:, 0], rows[:, 11])
    assert np.array(got).tobytes() == np.array(expected).tobytes()
