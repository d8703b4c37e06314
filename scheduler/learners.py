"""Simulated patients who relearn tasks, for testing schedules (not a model of any one device).

Skill. A patient's skill in a task is the difficulty they can just master: a trial at difficulty
D has capability ratio q = skill · exp(σ ε) / D, ε ~ N(0, 1) (σ = trial-to-trial noise), and
succeeds iff q ≥ 1, so P(success) = Φ(ln(skill / D) / σ). The task's metric follows from q the
way the station's does: range of motion = success angle · q (stiffer tool, less motion); peak
doorbell force = 15 N · min(skill · exp(σ ε), 1.2 D) (the patient pushes to 1.2 × the threshold
if able, the behaviour seed 000 §IV reports: "the force increased as the difficulty increased");
Pneu-WREX RMS error = 0.022 m / q; Theradrive time on target = q / (1 + q).

Learning. The challenge-point framework (Guadagnoli & Lee 2004, J. Mot. Behav. 36: 212-224)
holds that practice teaches most when it is neither too easy nor too hard for the learner. A
practice trial moves skill toward the patient's ceiling by rate · (ceiling − skill) · g, with
g = b + (1 − b) · exp(−(p − p*)² / (2 w²)), p the trial's expected success probability, p* ≈ 0.7
the optimal challenge, w its width and b a floor (every trial teaches a little). Test trials do
not teach. Between sessions the patient keeps a fraction `retention` of what they gained over
their initial skill and forgets the rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .task_bank import TaskSpec

__all__ = [
    "Cohort",
    "LearnerParams",
    "Patient",
    "between_sessions",
    "learning_gain",
    "performance",
    "practice",
    "success_probability",
]

#: The station's success level of each task, in its performance metric (see each station).
_SUCCESS_LEVEL = {
    "adapt_wrist/doorknob": 1.2,
    "adapt_wrist/faucet": 1.0,
    "adapt_wrist/jar": 0.25,
    "adapt_wrist/doorbell": 15.0,
}
_PNEU_ERROR_M = 0.022
#: Cohort priors per task: (mean initial skill, mean ceiling / initial, mean rate per trial).
#: The jar is the hardest ADAPT task and the doorbell the easiest, as for seed 000's subject.
_PRIORS = {
    "adapt_wrist/doorknob": (0.85, 1.7, 0.012),
    "adapt_wrist/jar": (0.65, 1.9, 0.010),
    "adapt_wrist/doorbell": (1.05, 1.5, 0.015),
}
_DEFAULT_PRIOR = (0.8, 1.7, 0.012)


class LearnerParams(BaseModel):
    """Constants of the learning model shared by every patient (module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    trial_noise: float = Field(default=0.15, gt=0.0, description="σ of ln q")
    challenge_success: float = Field(default=0.7, gt=0.0, lt=1.0, description="p*")
    challenge_width: float = Field(default=0.2, gt=0.0, description="w")
    gain_floor: float = Field(default=0.1, ge=0.0, le=1.0, description="b")


@dataclass(frozen=True)
class Patient:
    """One simulated patient: per-task skill state and learning parameters."""

    skill: dict[str, float]
    initial: dict[str, float]
    ceiling: dict[str, float]
    rate: dict[str, float]
    retention: float


def success_probability(skill: float, difficulty: float, params: LearnerParams) -> float:
    """P(q ≥ 1) = Φ(ln(skill / difficulty) / σ)."""
    z = math.log(skill / difficulty) / params.trial_noise
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def learning_gain(skill: float, difficulty: float, params: LearnerParams) -> float:
    """The challenge factor g in [b, 1] of a practice trial (Guadagnoli & Lee 2004)."""
    p = success_probability(skill, difficulty, params)
    bell = math.exp(-((p - params.challenge_success) ** 2) / (2.0 * params.challenge_width**2))
    return params.gain_floor + (1.0 - params.gain_floor) * bell


def _metrics(q: float, capability: float, difficulty: float, spec: TaskSpec) -> dict[str, float]:
    success = float(q >= 1.0)
    metric = spec.performance_metric
    if metric == "range_of_motion_rad":
        return {metric: _SUCCESS_LEVEL[spec.name] * q, "success": success}
    if metric == "peak_force_n":
        force_n = _SUCCESS_LEVEL[spec.name] * min(capability, 1.2 * difficulty)
        return {metric: force_n, "success": success}
    if metric == "rms_error_m":
        return {metric: _PNEU_ERROR_M / q, "completed_fraction": 1.0}
    if metric == "time_on_target_fraction":
        return {metric: q / (1.0 + q)}
    raise ValueError(f"no learner model of metric {metric!r} (task {spec.name})")


def performance(
    skill: float,
    difficulty: float,
    spec: TaskSpec,
    rng: np.random.Generator,
    params: LearnerParams = LearnerParams(),  # noqa: B008 - frozen, hence safe to share
) -> tuple[dict[str, float], bool]:
    """One trial's metrics (as the station would report them) and its success."""
    capability = skill * math.exp(params.trial_noise * rng.standard_normal())
    metrics = _metrics(capability / difficulty, capability, difficulty, spec)
    return metrics, spec.succeeded(metrics)


def practice(
    patient: Patient,
    spec: TaskSpec,
    difficulty: float,
    rng: np.random.Generator,
    params: LearnerParams = LearnerParams(),  # noqa: B008
    *,
    learns: bool = True,
) -> tuple[dict[str, float], Patient]:
    """Run one trial; with `learns` (a practice trial) the patient learns from it."""
    skill = patient.skill[spec.name]
    metrics, _ = performance(skill, difficulty, spec, rng, params)
    if not learns:
        return metrics, patient
    step = patient.rate[spec.name] * (patient.ceiling[spec.name] - skill)
    new_skill = skill + step * learning_gain(skill, difficulty, params)
    return metrics, replace(patient, skill={**patient.skill, spec.name: new_skill})


def between_sessions(patient: Patient) -> Patient:
    """Day-to-day forgetting: keep `retention` of the gain over the initial skill."""
    kept = {
        name: patient.initial[name] + patient.retention * (s - patient.initial[name])
        for name, s in patient.skill.items()
    }
    return replace(patient, skill=kept)


class Cohort:
    """Seeded patients whose per-task parameters are drawn around the task priors.

    Per patient and task: initial skill = prior mean · test difficulty · lognormal(σ = 0.2);
    ceiling = initial · (1 + (prior ratio − 1) · lognormal(σ = 0.25)); rate = prior rate ·
    lognormal(σ = 0.3). Per patient: retention ~ Beta(17, 3) (mean 0.85).
    """

    def __init__(self, tasks: Sequence[TaskSpec], *, seed: int) -> None:
        self._tasks = tuple(tasks)
        self._seed = seed

    def patient(self, index: int) -> Patient:
        """Patient `index`, the same for the same seed whatever else was drawn."""
        rng = np.random.default_rng([self._seed, index])
        initial, ceiling, rate = {}, {}, {}
        for spec in self._tasks:
            mean_skill, ratio, mean_rate = _PRIORS.get(spec.name, _DEFAULT_PRIOR)
            skill0 = mean_skill * spec.test_difficulty * rng.lognormal(0.0, 0.2)
            initial[spec.name] = skill0
            ceiling[spec.name] = skill0 * (1.0 + (ratio - 1.0) * rng.lognormal(0.0, 0.25))
            rate[spec.name] = mean_rate * rng.lognormal(0.0, 0.3)
        retention = float(rng.beta(17.0, 3.0))
        return Patient(dict(initial), initial, ceiling, rate, retention)

    def patients(self, count: int) -> list[Patient]:
        """Patients 0 … count − 1."""
        return [self.patient(i) for i in range(count)]
