"""Invariants of eq. 14 allocation."""

from hypothesis import given
from hypothesis import strategies as st

from devices.adapt_wrist.protocol import allocate_trials

errors = st.lists(st.integers(0, 10), min_size=3, max_size=3)


@given(errors, errors, st.integers(0, 120), st.integers(0, 2))
def test_sums_to_session_and_monotone(pre, post, n, k) -> None:
    tasks = ["a", "b", "c"]
    base = allocate_trials(
        dict(zip(tasks, pre, strict=False)), dict(zip(tasks, post, strict=False)), n
    )
    assert sum(base.values()) == n
    if sum(p * q for p, q in zip(pre, post, strict=False)) == 0:
        return
    worse = list(pre)
    worse[k] += 1
    more = allocate_trials(
        dict(zip(tasks, worse, strict=False)), dict(zip(tasks, post, strict=False)), n
    )
    assert more[tasks[k]] >= base[tasks[k]]
