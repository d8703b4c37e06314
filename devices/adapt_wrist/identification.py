"""Offline learning of the station's models, and the file that caches them.

* f1 (eq. 9 of seed 000): the roll drive tracks a multi-sine with its PID and no hand on the
  tool; RFWR learns the current from the reference (ang, vel, acc), fields over the velocity.
* f2 (eq. 10): the drive holds still under position control while a hand twists the tool
  (a slow sweep up to ±3 N·m); RFWR learns −current from the measured torque.
* the task models (`task_models.train_task_models`), from the simulated real tools.

Training everything takes 10-30 s on a loaded 2-core machine, above the ~5 s a driver may
spend in its constructor, so `load_models` reads `learned_models.json` (shipped next to this
module, rebuilt with ``python -m devices.adapt_wrist.identification``) and trains only when the
file is missing or was built from other settings (its `fingerprint`).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from devices.adapt_wrist.admittance import CurrentModels, f1_features
from devices.adapt_wrist.karnopp import TaskModel
from devices.adapt_wrist.motion import JointPidParams
from devices.adapt_wrist.real_tools import REAL_TOOLS
from devices.adapt_wrist.sim import MODEL_PATH, AdaptWristSim, AdaptWristSimParams
from devices.adapt_wrist.task_models import TRAINING, train_task_models
from devices.learners.rfwr import Rfwr, RfwrParams, RfwrSnapshot

__all__ = [
    "MODEL_FILE",
    "LearnedModels",
    "build_models",
    "fingerprint",
    "learn_current_models",
    "load_models",
]

#: The cached models.
MODEL_FILE = Path(__file__).with_name("learned_models.json")
_VERSION = 2  # 2: RFWR metric learning as in rfwr.m (normalised rate, transient damping)
#: f1's excitation: (amplitude rad, frequency Hz) of each sine, and the run's length.
_MULTISINE = ((0.9, 0.35), (0.5, 0.9), (0.25, 1.9))
_F1_RUN_S = 12.0
#: f2's hand: 3 N·m · sin(0.25 π t^1.3), a sweep that slows and quickens, for 10 s.
_F2_SWEEP = (3.0, 0.25, 1.3)
_F2_RUN_S = 10.0
_F1_RFWR = RfwrParams(n_features=4, n_dep=1, init_d=(4.0,))
_F2_RFWR = RfwrParams(n_features=2, n_dep=1, init_d=(2.0,))


class LearnedModels(NamedTuple):
    """Everything the station learned offline, and how well (held-out RMS per task, N·m)."""

    tasks: dict[str, TaskModel]
    currents: CurrentModels
    heldout_rms_nm: dict[str, float]


def fingerprint() -> str:
    """Hash of every setting the models depend on (f1 and f2 are learned on the MJCF robot)."""
    settings = {
        "version": _VERSION,
        "tools": {k: v.model_dump() for k, v in REAL_TOOLS.items()},
        "training": {k: v.model_dump() for k, v in TRAINING.items()},
        "mjcf_sha256": hashlib.sha256(MODEL_PATH.read_bytes()).hexdigest(),
        "sim": AdaptWristSimParams().model_dump(),
        "pid": JointPidParams().model_dump(),
        "multisine": _MULTISINE,
        "f1_run_s": _F1_RUN_S,
        "f2_sweep": _F2_SWEEP,
        "f2_run_s": _F2_RUN_S,
        "f1_rfwr": _F1_RFWR.model_dump(),
        "f2_rfwr": _F2_RFWR.model_dump(),
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def _roll_run(sim: AdaptWristSim, seconds: float, reference, hand) -> np.ndarray:
    """Run the roll PID on `reference(t)`; rows (ang_ref, vel_ref, acc_ref, τ_meas, current)."""
    pid, period = JointPidParams(), sim.control_period_s
    kp, kd, ki, cap = pid.kp[3], pid.kd[3], pid.ki[3], pid.current_cap_a[3]
    command = np.zeros(9)
    command[4:7] = 1.0
    integral, previous, velocity, rows = 0.0, float(sim.measure()[3]), 0.0, []
    tare = float(sim.measure()[7])
    for i in range(round(seconds / period)):
        t = i * period
        q_ref, v_ref, a_ref = reference(t)
        m = sim.measure()
        angle = float(m[3])
        velocity += 0.17 * ((angle - previous) / period - velocity)  # ~30 Hz low-pass
        previous = angle
        integral += (q_ref - angle) * period
        current = kp * (q_ref - angle) + kd * (v_ref - velocity) + ki * integral
        current = min(max(current, -cap), cap)
        if i % 5 == 0 and t > 0.5:
            rows.append((q_ref, v_ref, a_ref, float(m[7]) - tare, current))
        command[3] = current
        sim.set_hand(torque_nm=hand(t), force_n=0.0)
        sim.apply(command)
        sim.advance()
    sim.set_hand(torque_nm=0.0, force_n=0.0)
    return np.array(rows)


def _multisine(t: float) -> tuple[float, float, float]:
    q = sum(a * math.sin(2 * math.pi * f * t) for a, f in _MULTISINE)
    v = sum(a * 2 * math.pi * f * math.cos(2 * math.pi * f * t) for a, f in _MULTISINE)
    acc = sum(-a * (2 * math.pi * f) ** 2 * math.sin(2 * math.pi * f * t) for a, f in _MULTISINE)
    return q, v, acc


def _fit(
    rows_dep: np.ndarray, features: np.ndarray, y: np.ndarray, params: RfwrParams, rng
) -> Rfwr:
    learner = Rfwr(params)
    for _ in range(2):
        for j in rng.permutation(y.size):
            learner.update(rows_dep[j : j + 1], features[j], y[j])
    return learner


def learn_current_models(sim: AdaptWristSim, *, seed: int = 0) -> CurrentModels:
    """f1 from sinusoidal excitation, f2 from holding still against a twisting hand."""
    rng = np.random.default_rng([seed, 99])
    sim.reset(rng=rng)
    motion = _roll_run(sim, _F1_RUN_S, _multisine, lambda t: 0.0)
    f1_x = np.array([f1_features(*row[:3]) for row in motion])
    f1 = _fit(motion[:, 1], f1_x, motion[:, 4], _F1_RFWR, rng)
    sim.reset(rng=rng)
    amplitude, rate, power = _F2_SWEEP
    force = _roll_run(
        sim,
        _F2_RUN_S,
        lambda t: (0.0, 0.0, 0.0),
        lambda t: amplitude * math.sin(rate * math.pi * t**power),
    )
    f2_x = np.column_stack([force[:, 3], np.ones(len(force))])
    f2 = _fit(force[:, 3], f2_x, -force[:, 4], _F2_RFWR, rng)
    return CurrentModels(f1.snapshot(), f2.snapshot())


def build_models(seed: int = 0) -> tuple[LearnedModels, dict]:
    """Train everything for `seed`; also return the JSON document of `MODEL_FILE`."""
    trained = train_task_models(seed)
    currents = learn_current_models(AdaptWristSim(), seed=seed)
    models = LearnedModels(
        {task: model for task, (model, _, _) in trained.items()},
        currents,
        {task: err for task, (_, _, err) in trained.items()},
    )
    document = {
        "fingerprint": fingerprint(),
        "seed": seed,
        "tasks": {task: model.to_json() for task, model in models.tasks.items()},
        "f1": currents.f1.to_json(),
        "f2": currents.f2.to_json(),
        "heldout_rms_nm": models.heldout_rms_nm,
    }
    return models, document


def _from_document(document: dict) -> LearnedModels:
    tasks = {
        task: TaskModel(
            RfwrSnapshot.from_json(data["fields"]),
            inertia_kg_m2=data["inertia_kg_m2"],
            band_rad_s=data["band_rad_s"],
            stiffness=data["stiffness"],
            viscous=data["viscous"],
        )
        for task, data in document["tasks"].items()
    }
    currents = CurrentModels(
        RfwrSnapshot.from_json(document["f1"]), RfwrSnapshot.from_json(document["f2"])
    )
    return LearnedModels(tasks, currents, dict(document["heldout_rms_nm"]))


def load_models(path: Path = MODEL_FILE) -> LearnedModels:
    """The cached models if `path` matches the current settings, else freshly trained ones."""
    if path.exists():
        document = json.loads(path.read_text())
        if document.get("fingerprint") == fingerprint() and document.get("seed") == 0:
            return _from_document(document)
    return build_models(0)[0]


if __name__ == "__main__":
    MODEL_FILE.write_text(json.dumps(build_models(0)[1]))
