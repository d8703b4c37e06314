"""Sanity of the simulated learners: the challenge point teaches most, forgetting, seeds."""

from __future__ import annotations

import numpy as np
import pytest

from scheduler.learners import (
    Cohort,
    LearnerParams,
    between_sessions,
    learning_gain,
    performance,
    practice,
    success_probability,
)
from scheduler.task_bank import DEFAULT_TASK_BANK, tasks_named

KNOB, JAR, BELL = tasks_named(("adapt_wrist/doorknob", "adapt_wrist/jar", "adapt_wrist/doorbell"))
PARAMS = LearnerParams()


def _skill_after(difficulty: float, trials: int = 60) -> float:
    patient = Cohort((KNOB,), seed=3).patient(0)
    rng = np.random.default_rng(0)
    for _ in range(trials):
        _, patient = practice(patient, KNOB, difficulty, rng, PARAMS)
    return patient.skill[KNOB.name]


def test_practice_near_the_challenge_point_teaches_most() -> None:
    skill = Cohort((KNOB,), seed=3).patient(0).skill[KNOB.name]
    # The difficulty at which this patient succeeds 70 % of the time (Φ⁻¹(0.7) ≈ 0.524).
    challenge = skill / np.exp(0.524 * PARAMS.trial_noise)
    near = _skill_after(challenge)
    assert near > _skill_after(challenge * 0.5) > skill
    assert near > _skill_after(challenge * 2.0) > skill
    assert learning_gain(skill, challenge, PARAMS) == pytest.approx(1.0, abs=1e-3)


def test_success_probability_closed_form() -> None:
    assert success_probability(1.0, 1.0, PARAMS) == pytest.approx(0.5)
    assert success_probability(2.0, 1.0, PARAMS) > 0.99


def test_tests_do_not_teach_and_sessions_forget() -> None:
    patient = Cohort((JAR,), seed=1).patient(0)
    rng = np.random.default_rng(0)
    _, same = practice(patient, JAR, 0.6, rng, PARAMS, learns=False)
    assert same == patient
    for _ in range(50):
        _, patient = practice(patient, JAR, 0.6, rng, PARAMS)
    after = between_sessions(patient)
    start = patient.initial[JAR.name]
    assert start < after.skill[JAR.name] < patient.skill[JAR.name]
    expected = start + patient.retention * (patient.skill[JAR.name] - start)
    assert after.skill[JAR.name] == pytest.approx(expected)


@pytest.mark.parametrize("spec", DEFAULT_TASK_BANK, ids=lambda s: s.name)
def test_metrics_agree_with_the_task_success_rule(spec) -> None:
    rng = np.random.default_rng(5)
    outcomes = [performance(1.0, spec.test_difficulty, spec, rng) for _ in range(200)]
    assert all(spec.performance_metric in m for m, _ in outcomes)
    rate = np.mean([ok for _, ok in outcomes])
    expected = success_probability(1.0, spec.test_difficulty, PARAMS)
    assert rate == pytest.approx(expected, abs=0.1)


def test_doorbell_force_rises_with_difficulty_when_able() -> None:
    forces = [
        performance(2.0, d, BELL, np.random.default_rng(0))[0]["peak_force_n"] for d in (0.5, 1.0)
    ]
    assert forces[1] == pytest.approx(2 * forces[0])


def test_cohort_is_seeded() -> None:
    assert Cohort(DEFAULT_TASK_BANK, seed=4).patients(3) == Cohort(
        DEFAULT_TASK_BANK, seed=4
    ).patients(3)
    assert Cohort(DEFAULT_TASK_BANK, seed=4).patient(0) != Cohort(
        DEFAULT_TASK_BANK, seed=5
    ).patient(0)
