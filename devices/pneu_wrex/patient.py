"""Simulated stroke patient at the Pneu-WREX cuff: arm weight and tone, impairment, slacking.

Everything is a force at the hand in the shoulder frame of Fig. 3 of seed 002 (N). With
q = FM / 66 the Fugl-Meyer arm score as a fraction (0 = no movement, 1 = unimpaired):

* Passive arm (`passive_arm_force_n`, applied by the simulation): weight W downwards
  (`arm_weight_n`, seed 002: "typically ~40 N"), tone as a spring of stiffness
  k_tone (1 - q) towards a flexed rest posture (hand down and towards the body, the flexor
  synergy), and viscous damping of the arm's tissues. The weight can be handed over linearly in
  the trial's first `handover_s` (a therapist letting go; default 0, the arm is in the cuff).
* Voluntary force, F_v = sat(u - q (K_fb e + D_fb e')), e = x - x_d, saturated in magnitude at
  the force capacity F_cap = c W q (c = `capacity_ratio`): the weaker the patient, the less
  force and the softer the online correction (movement quality).
* Slacking (Emken et al. 2007, ref. [37] of seed 002 / [18] of seed 001): the patient's
  feedforward effort u is adapted as a greedy trade of error against effort. The trial-by-trial
  rule u_{i+1} = f u_i - g e_i (f < 1: the effort cost makes the motor system forget) becomes,
  per unit time, u' = -u / tau_h - q kappa e, with the patient's own forgetting time constant
  tau_h and learning rate q kappa. At rest with a constant error the patient settles at
  u = -tau_h q kappa e: when the robot removes the error (an adaptive robot without forgetting
  integrates it away) the patient's effort decays to zero and the robot carries the arm, which
  is the slacking seed 002 reports; when the robot forgets too, the load settles where both
  forgetting rates balance, so stronger patients carry more of it.
* Motor noise: an Ornstein-Uhlenbeck force of standard deviation `noise_n` (1 - q), time
  constant 0.1 s, from the generator of the patient state (explicit seed), added to the
  saturated F_v: it is involuntary, so the capacity does not bound it.
* Relaxed (the first five movements of "relaxed to active"): F_v = 0 and u relaxes to 0 with a
  0.2 s time constant.

Parameter values are our choices (the papers give none); the experiment report lists them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "ArmParams",
    "PatientParams",
    "PatientState",
    "initial_patient_state",
    "passive_arm_force_n",
    "patient_step",
]

_NOISE_TAU_S = 0.1
_RELAX_TAU_S = 0.2
_FM_MAX = 66.0


class _Constants(NamedTuple):
    capacity_n: float
    effort_decay: float
    relax_decay: float
    learn_dt: float
    fb_stiffness: float
    fb_damping: float
    noise_rho: float
    noise_sd: float


class ArmParams(BaseModel):
    """Passive mechanics of the patient's arm at the cuff."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    arm_weight_n: float = Field(40.0, ge=0.0)
    arm_mass_kg: float = Field(2.0, gt=0.0)  # effective inertia of the arm at the forearm cuff
    tone_n_per_m: float = Field(0.0, ge=0.0)
    rest_m: tuple[float, float, float] = (-0.10, 0.15, -0.30)
    damping_n_s_per_m: float = Field(5.0, ge=0.0)
    handover_s: float = Field(0.0, ge=0.0)  # weight ramped in as the therapist lets go


class PatientParams(BaseModel):
    """The `patient` mapping of a Pneu-WREX trial (validated; see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    fugl_meyer: float = Field(30.0, ge=0.0, le=_FM_MAX)
    arm_weight_n: float = Field(40.0, gt=0.0, le=150.0)  # assistance is a percentage of it
    arm_mass_kg: float = Field(2.0, gt=0.0, le=10.0)
    max_tone_n_per_m: float = Field(30.0, ge=0.0)  # tone at FM = 0, falls linearly to 0 at 66
    capacity_ratio: float = Field(1.5, ge=0.0)  # c: force capacity at FM = 66, in arm weights
    feedback_stiffness_n_per_m: float = Field(300.0, ge=0.0)  # K_fb at FM = 66
    feedback_damping_n_s_per_m: float = Field(15.0, ge=0.0)  # D_fb at FM = 66
    learning_rate_n_per_m_s: float = Field(400.0, ge=0.0)  # kappa at FM = 66
    forgetting_tau_s: float = Field(5.0, gt=0.0)  # tau_h, the patient's own forgetting
    noise_n: float = Field(1.0, ge=0.0)  # motor noise at FM = 0
    handover_s: float = Field(0.0, ge=0.0)  # the therapist lets go of the arm over this time
    period_s: float = Field(0.001, gt=0.0)

    @property
    def ability(self) -> float:
        """q = FM / 66."""
        return self.fugl_meyer / _FM_MAX

    @property
    def capacity_n(self) -> float:
        """Largest voluntary force F_cap = c W q (N)."""
        return self.capacity_ratio * self.arm_weight_n * self.ability

    @cached_property
    def constants(self) -> _Constants:
        """Per-tick constants (computed once)."""
        q, dt = self.ability, self.period_s
        rho = math.exp(-dt / _NOISE_TAU_S)
        return _Constants(
            capacity_n=self.capacity_n,
            effort_decay=math.exp(-dt / self.forgetting_tau_s),
            relax_decay=math.exp(-dt / _RELAX_TAU_S),
            learn_dt=q * self.learning_rate_n_per_m_s * dt,
            fb_stiffness=q * self.feedback_stiffness_n_per_m,
            fb_damping=q * self.feedback_damping_n_s_per_m,
            noise_rho=rho,
            noise_sd=self.noise_n * (1.0 - q) * math.sqrt(1.0 - rho * rho),
        )

    def arm(self) -> ArmParams:
        """The passive arm this patient brings to the cuff."""
        return ArmParams(
            arm_weight_n=self.arm_weight_n,
            arm_mass_kg=self.arm_mass_kg,
            tone_n_per_m=self.max_tone_n_per_m * (1.0 - self.ability),
            handover_s=self.handover_s,
        )


def passive_arm_force_n(
    pos_m: np.ndarray, vel_m_s: np.ndarray, arm: ArmParams, time_s: float
) -> np.ndarray:
    """Weight, tone and tissue damping of the arm at the cuff (N) at `time_s` after reset.

    The weight is handed over linearly during the first `handover_s` (the therapist places the
    arm in the cuff and lets go), so a first session's zero amplitudes do not drop the arm.
    Plain floats for the three axes (cheaper than numpy calls at 1 kHz).
    """
    p, v, rest = pos_m.tolist(), vel_m_s.tolist(), arm.rest_m
    k, d = arm.tone_n_per_m, arm.damping_n_s_per_m
    force = [-k * (p[i] - rest[i]) - d * v[i] for i in range(3)]
    share = 1.0 if time_s >= arm.handover_s else time_s / arm.handover_s
    force[2] -= arm.arm_weight_n * share
    return np.array(force)


@dataclass
class PatientState:
    """The patient's feedforward effort u (N), motor-noise state (N) and random generator."""

    effort_n: list[float]
    noise_n: list[float]
    rng: np.random.Generator


def initial_patient_state(seed: int) -> PatientState:
    """No learned effort, no noise yet; the generator seeded with `seed`."""
    return PatientState([0.0] * 3, [0.0] * 3, np.random.default_rng(seed))


def patient_step(
    state: PatientState,
    measurement: np.ndarray,
    params: PatientParams,
    *,
    active: bool,
) -> tuple[np.ndarray, PatientState]:
    """Voluntary force for one period; measurement ``[x (3), x' (3), x_d (3), x_d' (3)]``.

    `state` is updated in place and returned. The three axes are plain floats: for 3-vectors
    Python arithmetic is several times cheaper than numpy calls, and this runs at 1 kHz.
    """
    c = params.constants
    effort, noise = state.effort_n, state.noise_n
    if not active:
        for k in range(3):
            effort[k] *= c.relax_decay
        return np.zeros(3), state
    m = measurement.tolist()
    draws = state.rng.standard_normal(3).tolist()
    cap = c.capacity_n
    force = [0.0, 0.0, 0.0]
    total = 0.0
    for k in range(3):
        err = m[k] - m[6 + k]
        u = effort[k] * c.effort_decay - c.learn_dt * err
        u = cap if u > cap else (-cap if u < -cap else u)
        effort[k] = u
        noise[k] = noise[k] * c.noise_rho + c.noise_sd * draws[k]
        f = u - c.fb_stiffness * err - c.fb_damping * (m[3 + k] - m[9 + k])
        force[k] = f
        total += f * f
    scale = cap / math.sqrt(total) if total > cap * cap else 1.0
    return np.array([force[k] * scale + noise[k] for k in range(3)]), state
