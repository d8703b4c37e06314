"""ADAPT's high-level adaptive task scheduler (seed 000 §III-A, §IV): how many, and how hard.

* Trial allocation, eq. 14 of seed 000: a task's share of a session's practice trials is
  proportional to PE_pre(s) · PE_post(s−1), its performance errors (failed test trials) in this
  session's pre-test and the previous session's post-test. Without a previous post-test (the
  first session) every task gets the same share, as in seed 000's first session.
* Difficulty, eq. 15 of seed 000: D_t = D_{t−1} (1 + α (P_t − P_ref)), from the task's latest
  practice trial, clipped to the task's range and the therapist's cap.

A session is a pre-test (N trials per task at its test difficulty, task by task in bank order),
then the practice trials (randomly interleaved with the caller's generator, or blocked), then a
post-test like the pre-test. Everything is a pure function of the bank, the patient's trial
history and the overrides, so a restarted scheduler plans and sets the same trials again.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .task_bank import TaskSpec, TherapistOverrides

__all__ = [
    "Phase",
    "PlannedTrial",
    "TrialRecord",
    "allocate_trials",
    "next_difficulty",
    "performance_error",
    "plan_session",
    "update_difficulty",
]

Phase = Literal["pretest", "practice", "posttest"]


@dataclass(frozen=True)
class TrialRecord:
    """One trial on the patient's record, as the scheduler needs it."""

    task: str
    phase: Phase
    session_index: int
    difficulty: float
    metrics: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PlannedTrial:
    """One trial of a session plan; practice difficulty is set at issue time (`next_difficulty`)."""

    index: int
    task: str
    phase: Phase


def update_difficulty(
    previous: float, performance: float, spec: TaskSpec, *, cap: float = math.inf
) -> float:
    """Eq. 15 of seed 000, clipped to [difficulty_min, min(difficulty_max, cap)].

    The cap (a therapist override) may lie below `difficulty_min`; then the cap wins.
    """
    updated = previous * (1.0 + spec.alpha * (performance - spec.p_ref))
    upper = min(spec.difficulty_max, cap)
    return min(max(updated, spec.difficulty_min), upper)


def allocate_trials(
    pre_errors: Mapping[str, float],
    post_errors: Mapping[str, float],
    total: int,
    *,
    minimum: int = 1,
) -> dict[str, int]:
    """Eq. 14 of seed 000: practice trials per task, ∝ PE_pre · PE_post, summing to `total`.

    Tasks are those of `pre_errors`; a task missing from `post_errors` counts as 0 there.
    Apportionment is Hamilton's (largest remainder; ties to the larger product, then to the
    earlier task) with a floor: a task whose quota is below `minimum` (e.g. an error of 0)
    gets `minimum`, and the rest is apportioned again among the others. If every product is
    0 the tasks share equally. The paper's 8·7, 5·5, 3·3 over 90 trials give 56 / 25 / 9.
    """
    names = list(pre_errors)
    if not names:
        raise ValueError("allocate_trials needs at least one task")
    if total < minimum * len(names):
        raise ValueError(f"total {total} < minimum {minimum} × {len(names)} tasks")
    products = {n: float(pre_errors[n]) * float(post_errors.get(n, 0.0)) for n in names}
    if any(p < 0 or not math.isfinite(p) for p in products.values()):
        raise ValueError(f"performance errors must be finite and >= 0, got {products}")
    if sum(products.values()) == 0.0:
        products = dict.fromkeys(names, 1.0)
    floored: dict[str, int] = {}
    while True:
        free = [n for n in names if n not in floored]
        left = total - minimum * len(floored)
        weight = sum(products[n] for n in free)
        quotas = {n: left * products[n] / weight if weight else 0.0 for n in free}
        low = [n for n in free if quotas[n] < minimum]
        if not low:
            break
        floored.update(dict.fromkeys(low, minimum))
    counts = {n: math.floor(q) for n, q in quotas.items()}
    order = sorted(free, key=lambda n: (-(quotas[n] - counts[n]), -products[n], names.index(n)))
    for n in order[: left - sum(counts.values())]:
        counts[n] += 1
    counts.update(floored)
    return {n: counts[n] for n in names}


def performance_error(results: Iterable[TrialRecord], spec: TaskSpec) -> int:
    """Seed 000 §IV: the number of failed trials of task `spec` among test `results`."""
    return sum(1 for r in results if r.task == spec.name and not spec.succeeded(dict(r.metrics)))


def next_difficulty(
    spec: TaskSpec,
    history: Sequence[TrialRecord],
    overrides: TherapistOverrides,
    *,
    phase: Phase = "practice",
) -> float:
    """The difficulty of the task's next trial of `phase`, from the record alone.

    A test trial runs at the task's test difficulty; a practice trial at eq. 15 applied to the
    task's latest practice trial (its difficulty and performance), or at `difficulty_initial`
    before any. Both respect the therapist's cap. A latest trial without the performance metric
    (e.g. aborted) leaves the difficulty as it was.
    """
    cap = overrides.difficulty_cap(spec.name)
    if phase != "practice":
        return min(spec.test_difficulty, cap)
    for record in reversed(history):
        if record.task == spec.name and record.phase == "practice":
            performance = record.metrics.get(spec.performance_metric)
            if performance is None:
                return min(record.difficulty, cap)
            return update_difficulty(record.difficulty, performance, spec, cap=cap)
    return min(spec.difficulty_initial, cap)


def _active_tasks(bank: Sequence[TaskSpec], overrides: TherapistOverrides) -> list[TaskSpec]:
    active = [
        s
        for s in bank
        if s.name not in overrides.excluded_tasks
        and s.device_kind not in overrides.excluded_devices
    ]
    if not active:
        raise ValueError("the overrides exclude every task of the bank")
    unknown = set(overrides.pinned_tasks) - {s.name for s in active}
    if unknown:
        raise ValueError(f"pinned tasks {sorted(unknown)} are not schedulable tasks of the bank")
    return active


def _test_errors(
    tasks: Sequence[TaskSpec], history: Sequence[TrialRecord], phase: Phase, session: int
) -> dict[str, int] | None:
    """Each task's performance error in one test, or None if that test is not on record."""
    records = [r for r in history if r.phase == phase and r.session_index == session]
    if not records:
        return None
    return {spec.name: performance_error(records, spec) for spec in tasks}


def _practice_counts(
    tasks: Sequence[TaskSpec],
    history: Sequence[TrialRecord],
    overrides: TherapistOverrides,
    session_index: int,
) -> dict[str, int]:
    """Pinned counts, and eq. 14 of seed 000 over the other tasks for the remaining trials."""
    pinned = overrides.pinned_tasks
    free = [s for s in tasks if s.name not in pinned]
    left = overrides.session_trials - sum(pinned.values())
    counts = dict(pinned)
    if free and left > 0:
        post = _test_errors(free, history, "posttest", session_index - 1)
        pre = _test_errors(free, history, "pretest", session_index)
        if post is None or pre is None:
            # No previous post-test (the first session): equal shares, as in seed 000's
            # first session; a session without a pre-test is treated alike.
            pre = post = {s.name: 1 for s in free}
        minimum = 1 if left >= len(free) else 0
        counts.update(allocate_trials(pre, post, left, minimum=minimum))
    return {s.name: counts.get(s.name, 0) for s in tasks}


def plan_session(
    bank: Sequence[TaskSpec],
    history: Sequence[TrialRecord],
    overrides: TherapistOverrides,
    *,
    session_index: int,
    rng: np.random.Generator,
    interleave: Literal["random", "blocked"] = "random",
    test_trials: int = 10,
) -> list[PlannedTrial]:
    """Session `session_index`: pre-test, practice allocated by eq. 14, post-test.

    Practice depends on this session's pre-test, so until the pre-test is on record the plan is
    the pre-test alone; plan again once it has run (the pre-test part is the same, and so is
    the rest for the same generator state). `test_trials` per task and test; practice is
    shuffled with `rng` ("random") or run task by task in bank order ("blocked").
    """
    tasks = _active_tasks(bank, overrides)
    tests = [s.name for s in tasks for _ in range(test_trials)]
    plan = [PlannedTrial(i, name, "pretest") for i, name in enumerate(tests)]
    names = {s.name for s in tasks}
    pretest_done = [
        r
        for r in history
        if r.phase == "pretest" and r.session_index == session_index and r.task in names
    ]
    if test_trials and len(pretest_done) < len(tests):
        return plan
    counts = _practice_counts(tasks, history, overrides, session_index)
    practice = [name for name, n in counts.items() for _ in range(n)]
    if interleave == "random":
        practice = [practice[i] for i in rng.permutation(len(practice))]
    elif interleave != "blocked":
        raise ValueError(f"interleave must be 'random' or 'blocked', got {interleave!r}")
    plan += [PlannedTrial(len(plan) + i, name, "practice") for i, name in enumerate(practice)]
    plan += [PlannedTrial(len(plan) + i, name, "posttest") for i, name in enumerate(tests)]
    return plan
