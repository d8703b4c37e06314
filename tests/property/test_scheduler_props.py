"""Invariants of the adaptive scheduler (eq. 14-15 of seed 000) over generated inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler.adaptive import TrialRecord, allocate_trials, plan_session, update_difficulty
from scheduler.task_bank import DEFAULT_TASK_BANK, TherapistOverrides

errors = st.integers(min_value=0, max_value=10)
tasks = st.lists(st.tuples(errors, errors), min_size=1, max_size=7)


@given(tasks, st.integers(min_value=7, max_value=300), st.integers(min_value=0, max_value=1))
def test_allocation_sums_to_total_and_respects_minimum(pairs, total, minimum) -> None:
    names = [f"t{i}" for i in range(len(pairs))]
    pre = dict(zip(names, [p for p, _ in pairs], strict=True))
    post = dict(zip(names, [q for _, q in pairs], strict=True))
    counts = allocate_trials(pre, post, total, minimum=minimum)
    assert sum(counts.values()) == total
    assert all(n >= minimum for n in counts.values())


@given(tasks, st.integers(min_value=7, max_value=300))
def test_allocation_is_monotone_in_the_error_product(pairs, total) -> None:
    names = [f"t{i}" for i in range(len(pairs))]
    pre = dict(zip(names, [p for p, _ in pairs], strict=True))
    post = dict(zip(names, [q for _, q in pairs], strict=True))
    counts = allocate_trials(pre, post, total)
    for a in names:
        for b in names:
            if pre[a] * post[a] > pre[b] * post[b]:
                assert counts[a] >= counts[b]


@given(
    st.sampled_from(DEFAULT_TASK_BANK),
    st.floats(min_value=0.01, max_value=10.0),
    st.floats(min_value=-100.0, max_value=100.0),
)
def test_difficulty_stays_in_bounds(spec, previous, performance) -> None:
    updated = update_difficulty(previous, performance, spec)
    assert spec.difficulty_min <= updated <= spec.difficulty_max


@settings(max_examples=25)
@given(st.integers(min_value=0, max_value=2**32 - 1), st.lists(errors, min_size=6, max_size=6))
def test_same_seed_same_plan(seed, failures) -> None:
    bank = DEFAULT_TASK_BANK[:6]
    history = [
        TrialRecord(spec.name, "pretest", 0, 1.0, {"success": float(i >= fails)})
        for spec, fails in zip(bank, failures, strict=True)
        for i in range(10)
    ]
    plans = [
        plan_session(
            bank, history, TherapistOverrides(), session_index=0, rng=np.random.default_rng(seed)
        )
        for _ in range(2)
    ]
    assert plans[0] == plans[1]
