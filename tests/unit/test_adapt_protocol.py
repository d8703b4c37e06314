"""Eq. 14 and eq. 15 of seed 000 on known inputs."""

import pytest

from devices.adapt_wrist.protocol import allocate_trials, update_difficulty


def test_paper_allocation_is_reproduced_from_error_products() -> None:
    # 8·7 = 56, 5·5 = 25, 3·3 = 9: the paper's 56 / 25 / 9 of 90 trials.
    pre = {"jar": 8, "doorknob": 5, "doorbell": 3}
    post = {"jar": 7, "doorknob": 5, "doorbell": 3}
    assert allocate_trials(pre, post, 90) == {"jar": 56, "doorknob": 25, "doorbell": 9}


def test_rounding_sums_to_session_and_zero_errors_split_evenly() -> None:
    out = allocate_trials({"a": 1, "b": 1, "c": 1}, {"a": 1, "b": 1, "c": 1}, 10)
    assert sum(out.values()) == 10 and out == {"a": 4, "b": 3, "c": 3}
    assert allocate_trials({"a": 0, "b": 0}, {"a": 3, "b": 0}, 6) == {"a": 3, "b": 3}


def test_difficulty_update_closed_form() -> None:
    assert update_difficulty(1.0, 1.2, 1.6, 0.5) == pytest.approx(0.8)
    assert update_difficulty(1.0, 12.0, 30.0, -0.02) == pytest.approx(1.36)
    assert update_difficulty(0.2, 0.0, 1.6, 0.5) == 0.1  # clamped at d_min
