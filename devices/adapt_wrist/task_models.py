"""Training the functional task models (seed 000 §III-B) on recordings of the real tools.

Pipeline per tool: record a session with the scripted subject (`real_tools.record_session`),
estimate the tool inertia by one global least-squares fit of τ on [acc, x̃] (eq. 3: inertia is
not state-dependent, so it is taken out of β), then feed y = τ − Î·acc sample by sample to
RFWR over the angle with the Karnopp features of eq. 5 (doorknob, faucet) or eq. 13 (jar).
Samples inside the zero-velocity band carry only a bound on the static friction, not the
dynamic model, and are left out. Training is deterministic for a seed.
"""

from __future__ import annotations

import copy

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from devices.adapt_wrist.karnopp import N_FEATURES, TaskModel, karnopp_features
from devices.adapt_wrist.real_tools import REAL_TOOLS, Recording, record_session, tool_torque_nm
from devices.learners.rfwr import Rfwr, RfwrParams

__all__ = [
    "TRAINING",
    "TaskTraining",
    "fit_task_model",
    "heldout_rms_nm",
    "init_d_sweep",
    "train_task_models",
    "truth_heldout_rms_nm",
]


class TaskTraining(BaseModel):
    """How one tool's model is trained (values where the paper is silent are ours)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    stiffness: bool
    viscous: bool
    init_d_per_rad2: float = Field(gt=0.0)
    band_rad_s: float = Field(0.05, gt=0.0)
    cycles: int = Field(4, gt=0)
    heldout_cycles: int = Field(2, ge=0)
    epochs: int = Field(3, gt=0)
    # Schaal's rfwr.m values, on angle and torque normalised by the recorded ranges.
    metric_rate: float = Field(250.0, ge=0.0)
    penalty: float = Field(1.0e-7, ge=0.0)


#: Per-task training settings; eq. 13 (no stiffness, zero viscosity) for the jar.
TRAINING = {
    "doorknob": TaskTraining(stiffness=True, viscous=True, init_d_per_rad2=150.0),
    "jar": TaskTraining(stiffness=False, viscous=False, init_d_per_rad2=1200.0),
    "faucet": TaskTraining(stiffness=True, viscous=True, init_d_per_rad2=60.0),
}


def _features(rec: Recording, index: np.ndarray, t: TaskTraining) -> np.ndarray:
    return np.array(
        [
            karnopp_features(
                rec.angle_rad[i],
                rec.velocity_rad_s[i],
                t.band_rad_s,
                stiffness=t.stiffness,
                viscous=t.viscous,
            )
            for i in index
        ]
    ).reshape(-1, N_FEATURES)


def _moving(rec: Recording, t: TaskTraining, *, heldout: bool) -> np.ndarray:
    split = rec.cycle >= t.cycles if heldout else rec.cycle < t.cycles
    return np.flatnonzero(split & (np.abs(rec.velocity_rad_s) > t.band_rad_s))


def fit_task_model(
    rec: Recording, t: TaskTraining, *, rng: np.random.Generator
) -> tuple[TaskModel, Rfwr]:
    """Inertia by least squares, then RFWR sample by sample over shuffled epochs.

    RFWR's metric rate and penalty act on data normalised as in rfwr.m: angle and torque divided
    by half their recorded peak-to-peak range, so both span about [-1, 1].
    """
    index = _moving(rec, t, heldout=False)
    x = _features(rec, index, t)
    design = np.column_stack([rec.acceleration_rad_s2[index], x])
    solution = np.linalg.lstsq(design, rec.torque_nm[index], rcond=None)[0]
    inertia = max(float(solution[0]), 1.0e-4)
    y = rec.torque_nm[index] - inertia * rec.acceleration_rad_s2[index]
    angles = rec.angle_rad[index]
    learner = Rfwr(
        RfwrParams(
            n_features=N_FEATURES,
            n_dep=1,
            init_d=(t.init_d_per_rad2,),
            metric_rate=t.metric_rate,
            penalty=t.penalty,
            input_scale=(0.5 * float(np.ptp(angles)),),
            output_scale=0.5 * float(np.ptp(y)),
        )
    )
    for _ in range(t.epochs):
        for j in rng.permutation(index.size):
            learner.update(angles[j : j + 1], x[j], y[j])
    model = TaskModel(
        learner.snapshot(),
        inertia_kg_m2=inertia,
        band_rad_s=t.band_rad_s,
        stiffness=t.stiffness,
        viscous=t.viscous,
    )
    return model, learner


def heldout_rms_nm(model: TaskModel, rec: Recording, t: TaskTraining) -> float:
    """RMS error of the predicted hand torque (model + Î·acc) on the held-out cycles."""
    index = _moving(rec, t, heldout=True)
    predicted = np.array(
        [
            model.torque_nm(rec.angle_rad[i], rec.velocity_rad_s[i])
            + model.inertia_kg_m2 * rec.acceleration_rad_s2[i]
            for i in index
        ]
    )
    return float(np.sqrt(np.mean((predicted - rec.torque_nm[index]) ** 2)))


def truth_heldout_rms_nm(task: str, rec: Recording) -> float:
    """The same RMS for the real tool's own sliding model (`tool_torque_nm` + I·acc).

    The error floor of the data: no Karnopp model can beat the tool's own dynamic friction on
    samples that include breakaway (static friction above dynamic) and sensor noise.
    """
    p, index = REAL_TOOLS[task], _moving(rec, TRAINING[task], heldout=True)
    truth = np.array(
        [
            tool_torque_nm(p, rec.angle_rad[i], rec.velocity_rad_s[i])
            + p.inertia_kg_m2 * rec.acceleration_rad_s2[i]
            for i in index
        ]
    )
    return float(np.sqrt(np.mean((truth - rec.torque_nm[index]) ** 2)))


def _recorded(task: str, seed: int) -> tuple[Recording, np.random.Generator]:
    """The tool's recording for `seed`, and the generator (its state after recording)."""
    t = TRAINING[task]
    rng = np.random.default_rng([seed, list(TRAINING).index(task)])
    return record_session(REAL_TOOLS[task], cycles=t.cycles + t.heldout_cycles, rng=rng), rng


def train_task_models(seed: int = 0) -> dict[str, tuple[TaskModel, Recording, float]]:
    """Every rotary task: (model, its recording, held-out RMS error in N·m), for one seed."""
    out = {}
    for task, t in TRAINING.items():
        rec, rng = _recorded(task, seed)
        model, _ = fit_task_model(rec, t, rng=rng)
        out[task] = (model, rec, heldout_rms_nm(model, rec, t))
    return out


def init_d_sweep(
    task: str, factors: tuple[float, ...], seed: int = 0, *, shipped: TaskModel | None = None
) -> dict[str, list]:
    """Field count and held-out RMS (N·m) with init_D scaled by each factor, on one recording.

    Seed 000 gives neither init_D nor w_gen, and the field count follows init_D: a field is
    created where no field is activated above w_gen, so narrower initial fields mean more of
    them. The shuffles are the same for every factor (factor 1 is the shipped model).
    `shipped`: `train_task_models(seed)`'s model of `task`, if the caller has it. Factor 1 is
    that very fit (same recording, shuffles and settings), so it is taken instead of refit.
    """
    t = TRAINING[task]
    rec, rng = _recorded(task, seed)
    out: dict[str, list] = {"init_d_per_rad2": [], "fields": [], "heldout_rms_nm": []}
    for factor in factors:
        scaled = t.model_copy(update={"init_d_per_rad2": t.init_d_per_rad2 * factor})
        if factor == 1.0 and shipped is not None:
            model = shipped
        else:
            model, _ = fit_task_model(rec, scaled, rng=copy.deepcopy(rng))
        out["init_d_per_rad2"].append(scaled.init_d_per_rad2)
        out["fields"].append(model.fields.n_fields)
        out["heldout_rms_nm"].append(heldout_rms_nm(model, rec, scaled))
    return out
