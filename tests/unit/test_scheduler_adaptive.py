"""Unit tests of the adaptive scheduler: eq. 14-15 of seed 000, test errors, session plans."""

from __future__ import annotations

import numpy as np
import pytest

from scheduler.adaptive import (
    TrialRecord,
    allocate_trials,
    next_difficulty,
    performance_error,
    plan_session,
    update_difficulty,
)
from scheduler.task_bank import (
    DEFAULT_TASK_BANK,
    TaskSpec,
    TherapistOverrides,
    success_rule_for,
    tasks_named,
)

KNOB, JAR, BELL = tasks_named(("adapt_wrist/doorknob", "adapt_wrist/jar", "adapt_wrist/doorbell"))
BANK = (KNOB, JAR, BELL)
NONE = TherapistOverrides()


def test_eq15_closed_form_positive_alpha() -> None:
    # D_t = D_{t-1} (1 + α (P − P_ref)): 1.0 · (1 + 0.23 · (1.8 − 1.3)) = 1.115.
    assert update_difficulty(1.0, 1.8, KNOB) == pytest.approx(1.0 + 0.23 * 0.5)


def test_eq15_negative_alpha_raises_difficulty_below_reference() -> None:
    # Doorbell (α < 0, seed 000): a 12 N push below P_ref = 18 N makes the bell harder.
    expected = 1.0 * (1.0 + (-0.017) * (12.0 - 18.0))
    assert update_difficulty(1.0, 12.0, BELL) == pytest.approx(expected)
    assert expected > 1.0


def test_eq15_bounds_and_cap() -> None:
    assert update_difficulty(2.9, 100.0, KNOB) == KNOB.difficulty_max
    assert update_difficulty(0.31, -100.0, KNOB) == KNOB.difficulty_min
    assert update_difficulty(1.0, 3.0, KNOB, cap=1.2) == 1.2


def test_eq14_paper_example() -> None:
    pre = {"jar": 8, "doorknob": 5, "doorbell": 3}
    post = {"jar": 7, "doorknob": 5, "doorbell": 3}
    assert allocate_trials(pre, post, 90) == {"jar": 56, "doorknob": 25, "doorbell": 9}


def test_eq14_sum_minimum_and_zero_errors() -> None:
    counts = allocate_trials({"a": 0, "b": 10, "c": 1}, {"a": 9, "b": 10, "c": 1}, 50, minimum=3)
    assert sum(counts.values()) == 50
    assert counts["a"] == 3 and counts["c"] == 3 and counts["b"] == 44


def test_eq14_all_zero_shares_equally_with_largest_remainder() -> None:
    assert allocate_trials({"a": 0, "b": 0, "c": 0}, {}, 10) == {"a": 4, "b": 3, "c": 3}


def test_eq14_rejects_impossible_minimum() -> None:
    with pytest.raises(ValueError, match="minimum"):
        allocate_trials({"a": 1, "b": 1}, {"a": 1, "b": 1}, 3, minimum=2)


def _test(spec, phase, session, successes, failures):
    ok = [TrialRecord(spec.name, phase, session, 1.0, {"success": 1.0})] * successes
    bad = [TrialRecord(spec.name, phase, session, 1.0, {"success": 0.0})] * failures
    return ok + bad


def test_performance_error_counts_failures_of_that_task() -> None:
    records = _test(JAR, "pretest", 0, 3, 7) + _test(KNOB, "pretest", 0, 10, 0)
    assert performance_error(records, JAR) == 7
    assert performance_error(records, KNOB) == 0
    missing = [TrialRecord(JAR.name, "pretest", 0, 1.0, {})]
    assert performance_error(missing, JAR) == 1


def test_first_session_plan_structure() -> None:
    rng = np.random.default_rng(0)
    pre_only = plan_session(BANK, [], NONE, session_index=0, rng=rng)
    assert [t.phase for t in pre_only] == ["pretest"] * 30
    history = [r for spec in BANK for r in _test(spec, "pretest", 0, 5, 5)]
    plan = plan_session(BANK, history, NONE, session_index=0, rng=np.random.default_rng(0))
    assert plan[:30] == pre_only
    assert [t.index for t in plan] == list(range(150))
    practice = [t.task for t in plan if t.phase == "practice"]
    assert {n: practice.count(n) for n in set(practice)} == {s.name: 30 for s in BANK}
    assert practice != sorted(practice, key=[s.name for s in BANK].index)
    assert [t.phase for t in plan[120:]] == ["posttest"] * 30


def test_second_session_uses_eq14_and_blocked_order() -> None:
    history = (
        _test(JAR, "posttest", 0, 3, 7)
        + _test(KNOB, "posttest", 0, 5, 5)
        + _test(BELL, "posttest", 0, 7, 3)
        + _test(JAR, "pretest", 1, 2, 8)
        + _test(KNOB, "pretest", 1, 5, 5)
        + _test(BELL, "pretest", 1, 7, 3)
    )
    plan = plan_session(
        BANK, history, NONE, session_index=1, rng=np.random.default_rng(1), interleave="blocked"
    )
    practice = [t.task for t in plan if t.phase == "practice"]
    assert practice == [KNOB.name] * 25 + [JAR.name] * 56 + [BELL.name] * 9


def test_overrides_pin_exclude_and_cap() -> None:
    overrides = TherapistOverrides(
        pinned_tasks={KNOB.name: 10},
        excluded_devices=("pneu_wrex", "theradrive"),
        excluded_tasks=("adapt_wrist/faucet",),
        max_difficulty={JAR.name: 0.8},
        session_trials=40,
    )
    plan = plan_session(
        DEFAULT_TASK_BANK,
        [],
        overrides,
        session_index=0,
        rng=np.random.default_rng(0),
        test_trials=0,
    )
    practice = [t.task for t in plan if t.phase == "practice"]
    assert practice.count(KNOB.name) == 10 and len(practice) == 40
    assert set(practice) == {KNOB.name, JAR.name, BELL.name}
    assert next_difficulty(JAR, [], overrides) == 0.8
    assert next_difficulty(JAR, [], overrides, phase="posttest") == 0.8


def test_next_difficulty_replays_latest_practice_trial() -> None:
    assert next_difficulty(KNOB, [], NONE) == KNOB.difficulty_initial
    history = [
        TrialRecord(KNOB.name, "practice", 0, 1.5, {"range_of_motion_rad": 1.0}),
        TrialRecord(JAR.name, "practice", 0, 2.0, {"range_of_motion_rad": 0.1}),
        TrialRecord(KNOB.name, "posttest", 0, 1.0, {"range_of_motion_rad": 0.2}),
    ]
    assert next_difficulty(KNOB, history, NONE) == pytest.approx(1.5 * (1 + 0.23 * (1.0 - 1.3)))
    assert next_difficulty(KNOB, history, NONE, phase="pretest") == KNOB.test_difficulty
    assert next_difficulty(KNOB, list(history), NONE) == next_difficulty(KNOB, history, NONE)


def test_same_seed_same_plan() -> None:
    history = [r for spec in BANK for r in _test(spec, "pretest", 0, 4, 6)]
    a = plan_session(BANK, history, NONE, session_index=0, rng=np.random.default_rng(7))
    b = plan_session(BANK, history, NONE, session_index=0, rng=np.random.default_rng(7))
    assert a == b


def test_task_spec_validation() -> None:
    with pytest.raises(ValueError):
        TaskSpec.model_validate(KNOB.model_dump() | {"alpha": 0.0})
    with pytest.raises(ValueError):
        TherapistOverrides(pinned_tasks={"a/b": 100}, session_trials=10)


def test_every_bank_task_sends_its_test_rule_and_block_sessions_find_it() -> None:
    for spec in DEFAULT_TASK_BANK:
        assert success_rule_for(spec.device_kind, spec.task) == spec.success_rule
    side_to_side = success_rule_for("pneu_wrex", "side_to_side")
    assert side_to_side is not None and side_to_side.minimum is None
    assert side_to_side.judge({"rms_error_m": 0.02})
    assert not side_to_side.judge({"rms_error_m": 0.03})
    assert success_rule_for("theradrive", "no_such_task") is None
