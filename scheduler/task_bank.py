"""The tasks the adaptive scheduler can choose from, and the therapist's overrides.

A `TaskSpec` says how one station task is run (`task`, `mode`, duration), which `TrialResult`
metric is its performance P_t of eq. 15 of seed 000, the challenge point P_ref and the signed
learning rate α of that update, the difficulty range, and how a test trial is judged a failure
for the performance error of eq. 14 (seed 000 §IV: "the number of failure trials at the specific
difficulty in the test session").

Sign of α (seed 000 §IV: "α must be negative for doorbell pushing and positive for the other
two tasks"): eq. 15 settles at P_t = P_ref only if α · dP/dD < 0. A harder rotary tool (stiffer,
eq. 6) turns less far and a harder Theradrive target is smaller, so P falls with D and α > 0; the
doorbell's threshold force rises with D and the patient pushes harder to meet it, and a Pneu-WREX
controller that forgets faster leaves a larger tracking error, so P rises with D and α < 0. Each
|α| is chosen so that the loop gain |α · D · dP/dD| is about 0.3 per trial at P_ref: one trial
corrects about a third of a deviation, and the ~15 % trial-to-trial noise moves D by about 5 %.

Success (for the performance error) is `success_min ≤ metrics[success_metric] ≤ success_max`;
for ADAPT's 0/1 `success` metric that is `success_min = 0.5`. Pneu-WREX and Theradrive have no
success rule of their own (a trial that ran to its end is all they know), so theirs is on the
performance metric. Every trial command carries its task's rule (`SuccessRule`), so the
`success` in the history is this verdict on every device.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocols import SuccessRule

__all__ = [
    "DEFAULT_TASK_BANK",
    "DeviceKind",
    "TaskSpec",
    "TherapistOverrides",
    "success_rule_for",
    "tasks_named",
]

DeviceKind = Literal["adapt_wrist", "pneu_wrex", "theradrive"]


class TaskSpec(BaseModel):
    """One schedulable task: a station task, its eq. 15 parameters and its test rule."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[a-z_]+/[a-z_]+$", description="'device_kind/task'")
    device_kind: DeviceKind
    task: str
    mode: str
    test_mode: str
    trial_duration_s: float = Field(gt=0.0)
    performance_metric: str
    p_ref: float
    alpha: float = Field(description="signed eq. 15 rate, per unit of the performance metric")
    difficulty_min: float = Field(gt=0.0)
    difficulty_max: float = Field(gt=0.0)
    difficulty_initial: float = Field(gt=0.0)
    test_difficulty: float = Field(gt=0.0)
    success_metric: str
    success_min: float = -float("inf")
    success_max: float = float("inf")

    @model_validator(mode="after")
    def _check(self) -> TaskSpec:
        if self.name != f"{self.device_kind}/{self.task}":
            raise ValueError(f"name must be {self.device_kind}/{self.task!r}, got {self.name!r}")
        lo, hi = self.difficulty_min, self.difficulty_max
        for field in ("difficulty_initial", "test_difficulty"):
            value = getattr(self, field)
            if not lo <= value <= hi:
                raise ValueError(f"{field} must be within [{lo}, {hi}], got {value}")
        if self.alpha == 0.0:
            raise ValueError("alpha must be nonzero (its sign depends on the task, eq. 15)")
        return self

    @property
    def success_rule(self) -> SuccessRule:
        """The test rule, as sent to the station with each trial."""
        low, high = self.success_min, self.success_max
        return SuccessRule(
            metric=self.success_metric,
            minimum=low if math.isfinite(low) else None,
            maximum=high if math.isfinite(high) else None,
        )

    def succeeded(self, metrics: dict[str, float]) -> bool:
        """Whether a trial with these metrics is a success (a missing metric is a failure)."""
        return self.success_rule.judge(metrics)


def _adapt(task: str, metric: str, p_ref: float, alpha: float, d_max: float) -> TaskSpec:
    """An ADAPT task: Diff of eq. 6 of seed 000 scales the tool model, Diff = 1 the real tool."""
    return TaskSpec(
        name=f"adapt_wrist/{task}",
        device_kind="adapt_wrist",
        task=task,
        mode="practice",
        test_mode="test",
        trial_duration_s=20.0,
        performance_metric=metric,
        p_ref=p_ref,
        alpha=alpha,
        difficulty_min=0.3,
        difficulty_max=d_max,
        difficulty_initial=1.0,
        test_difficulty=1.0,
        success_metric="success",
        success_min=0.5,
    )


#: A Pneu-WREX trial is one whole protocol of seed 002 (devices/pneu_wrex/protocols.py): the
#: spatial tracking's three repetitions over home and seven targets, the side to side's 20
#: movements, both at the paper's 0.12 m/s.
_PNEU_WREX_PROTOCOL_S = {"spatial_tracking": 185.6, "side_to_side": 105.8}

#: Every station's tasks. P_ref choices (the paper leaves them to "pilot testing", §IV):
#: * doorknob / faucet / jar, range of motion: a little (~8 %) above the success angle of the
#:   station (1.2 / 1.0 / 0.25 rad), so a patient held at P_ref just clears the target about
#:   70 % of the time, the challenge point; α > 0 (seed 000), |α| · P_ref ≈ 0.3 per trial.
#: * doorbell, peak force: 18 N, 1.2 × the 15 N threshold of Diff = 1 ("values close to maximum
#:   possible performance", §IV); α < 0 (seed 000): the threshold rises until the push reaches
#:   18 N. |α| · P_ref ≈ 0.3.
#: * Pneu-WREX spatial tracking / side to side, RMS error: a target error of 0.02 m, below the
#:   0.022 m that counts as a successful trial; D scales the forgetting rate (tau = 10 s / D,
#:   D = 1 seed 002's tau; the cursor keeps the paper's 0.12 m/s), and α < 0 because the error
#:   rises with D (at rest the unsupported weight sags ∝ D, eq. 18 of seed 002); |α| · P_ref =
#:   0.3. Tests at D = 1: the paper's controller.
#: * Theradrive tracking, time on target (|e| ≤ half the 0.25 rad / D target RMS): 0.52, just
#:   above the 0.5 that counts as success; α > 0 as a smaller target lowers it; the loop gain
#:   D · dP/dD ≈ −0.25, so α = 1.2.
DEFAULT_TASK_BANK: tuple[TaskSpec, ...] = (
    _adapt("doorknob", "range_of_motion_rad", p_ref=1.3, alpha=0.23, d_max=3.0),
    _adapt("jar", "range_of_motion_rad", p_ref=0.27, alpha=1.1, d_max=3.0),
    _adapt("doorbell", "peak_force_n", p_ref=18.0, alpha=-0.017, d_max=2.0),
    _adapt("faucet", "range_of_motion_rad", p_ref=1.08, alpha=0.28, d_max=3.0),
    *(
        TaskSpec(
            name=f"pneu_wrex/{task}",
            device_kind="pneu_wrex",
            task=task,
            mode="aan_forgetting",
            test_mode="aan_forgetting",
            trial_duration_s=duration_s,
            performance_metric="rms_error_m",
            p_ref=0.02,
            alpha=-15.0,
            difficulty_min=0.25,
            difficulty_max=4.0,
            difficulty_initial=1.0,
            test_difficulty=1.0,
            success_metric="rms_error_m",
            success_max=0.022,
        )
        for task, duration_s in _PNEU_WREX_PROTOCOL_S.items()
    ),
    TaskSpec(
        name="theradrive/tracking",
        device_kind="theradrive",
        task="tracking",
        mode="position_adaptive",
        test_mode="position_adaptive",
        trial_duration_s=60.0,
        performance_metric="time_on_target_fraction",
        p_ref=0.52,
        alpha=1.2,
        difficulty_min=0.5,
        difficulty_max=4.0,
        difficulty_initial=1.0,
        test_difficulty=1.0,
        success_metric="time_on_target_fraction",
        success_min=0.5,
    ),
)


def tasks_named(names: tuple[str, ...], bank: tuple[TaskSpec, ...] = DEFAULT_TASK_BANK):
    """The specs of `names`, in that order; an unknown name is a `KeyError`."""
    by_name = {spec.name: spec for spec in bank}
    missing = [name for name in names if name not in by_name]
    if missing:
        raise KeyError(f"tasks {missing} not in the bank; known: {sorted(by_name)}")
    return tuple(by_name[name] for name in names)


def success_rule_for(device_kind: str, task: str) -> SuccessRule | None:
    """The bank's test rule for a station task (None if the bank does not schedule it)."""
    name = f"{device_kind}/{task}"
    return next((spec.success_rule for spec in DEFAULT_TASK_BANK if spec.name == name), None)


class TherapistOverrides(BaseModel):
    """What the therapist fixes by hand; the adaptive scheduler decides the rest.

    * `pinned_tasks`: task → practice trials per session, taken out of eq. 14's allocation
      (which shares the remaining trials among the other tasks);
    * `excluded_tasks`, `excluded_devices`: never scheduled;
    * `max_difficulty`: a cap per task name, and `max_difficulty_all` for every task; they
      bound eq. 15 and the test difficulty alike (the lower of the two caps wins);
    * `session_trials`: practice trials per session (pinned ones included).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    pinned_tasks: dict[str, int] = Field(default_factory=dict)
    excluded_tasks: tuple[str, ...] = ()
    excluded_devices: tuple[DeviceKind, ...] = ()
    max_difficulty: dict[str, float] = Field(default_factory=dict)
    max_difficulty_all: float | None = Field(default=None, gt=0.0)
    session_trials: int = Field(default=90, ge=1)

    @model_validator(mode="after")
    def _check(self) -> TherapistOverrides:
        if any(n < 0 for n in self.pinned_tasks.values()):
            raise ValueError(f"pinned trial counts must be >= 0, got {self.pinned_tasks}")
        if sum(self.pinned_tasks.values()) > self.session_trials:
            raise ValueError(
                f"pinned trials {sum(self.pinned_tasks.values())} exceed "
                f"session_trials {self.session_trials}"
            )
        if clash := set(self.pinned_tasks) & set(self.excluded_tasks):
            raise ValueError(f"tasks both pinned and excluded: {sorted(clash)}")
        if any(cap <= 0 for cap in self.max_difficulty.values()):
            raise ValueError(f"difficulty caps must be > 0, got {self.max_difficulty}")
        return self

    def difficulty_cap(self, name: str) -> float:
        """The lowest cap that applies to task `name` (inf if none)."""
        caps = [self.max_difficulty.get(name, float("inf"))]
        if self.max_difficulty_all is not None:
            caps.append(self.max_difficulty_all)
        return min(caps)
