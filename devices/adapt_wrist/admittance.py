"""Low-level admittance controller of seed 000 §III-C (Fig. 5, eq. 8-12), pure numpy.

One `admittance_step` per control period:
1. the functional task model integrates the desired state one period on (eq. 7, with the
   difficulty of eq. 6) from the hand torque the F/T sensor measured;
2. the motor current is eq. 12: cur = f1(ang_d, vel_d, acc_d) − f2(τ_measured)
   + K_d (vel_d − vel) + K_p (ang_d − ang), capped at `current_cap_a`.

f1 (motion model, eq. 9) and f2 (force model, eq. 10) are RFWR snapshots learned offline
(`identification`). Where eq. 7 says "the current state is measured by the encoder", we
integrate from the previous desired state instead (a virtual tool the PD of eq. 12 tracks): the
measured velocity is a differentiated encoder signal whose noise, fed back through a 2-5 g·m²
virtual inertia, would make acc_d jump by tens of rad/s² each period. The PD keeps the robot on
the virtual tool, so the two differ by the tracking error, which the experiment reports.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from devices.adapt_wrist.karnopp import TaskModel
from devices.learners.rfwr import RfwrSnapshot

__all__ = [
    "AdmittanceMeasurement",
    "AdmittanceParams",
    "AdmittanceState",
    "CurrentModels",
    "admittance_step",
    "f1_features",
]


class AdmittanceParams(BaseModel):
    """Gains and caps of eq. 12 (our values; the paper gives none)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    period_s: float = Field(0.001, gt=0.0)
    kp_a_per_rad: float = Field(25.0, ge=0.0)
    kd_a_s_per_rad: float = Field(0.6, ge=0.0)
    current_cap_a: float = Field(5.0, gt=0.0)
    angle_range_rad: tuple[float, float] = (-3.0, 3.0)
    min_display_inertia_kg_m2: float = Field(0.004, gt=0.0)


class AdmittanceState(NamedTuple):
    """Desired (virtual-tool) angle and velocity."""

    angle_d_rad: float
    velocity_d_rad_s: float


class AdmittanceMeasurement(NamedTuple):
    """Encoder angle, filtered velocity and the tared hand torque about the tool axis."""

    angle_rad: float
    velocity_rad_s: float
    torque_nm: float


class CurrentModels(NamedTuple):
    """The learned current models: f1 over the desired velocity, f2 over the measured torque."""

    f1: RfwrSnapshot
    f2: RfwrSnapshot


_F1 = np.zeros(4)
_F2 = np.zeros(2)
_DEP = np.zeros(1)


def f1_features(angle_rad: float, velocity_rad_s: float, acc_rad_s2: float, out=None) -> np.ndarray:
    """Local linear features of f1 (eq. 9): [ang_d, vel_d, acc_d, 1]."""
    x = np.empty(4) if out is None else out
    x[0], x[1], x[2], x[3] = angle_rad, velocity_rad_s, acc_rad_s2, 1.0
    return x


def admittance_step(
    state: AdmittanceState,
    measurement: AdmittanceMeasurement,
    params: AdmittanceParams,
    *,
    task: TaskModel,
    models: CurrentModels,
    diff=1.0,
) -> tuple[float, AdmittanceState, float]:
    """Eq. 7 then eq. 12 of seed 000: (motor current in A, next state, acc_d in rad/s²)."""
    angle_d, velocity_d, acc_d = task.desired_step(
        state.angle_d_rad, state.velocity_d_rad_s, measurement.torque_nm, params.period_s, diff
    )
    low, high = params.angle_range_rad
    if not low <= angle_d <= high:  # the tool's end stop: the virtual tool stops there
        angle_d, velocity_d, acc_d = min(max(angle_d, low), high), 0.0, 0.0
    _DEP[0] = velocity_d
    motion = models.f1.predict(_DEP, f1_features(angle_d, velocity_d, acc_d, _F1))
    _DEP[0] = measurement.torque_nm
    _F2[0], _F2[1] = measurement.torque_nm, 1.0
    force = models.f2.predict(_DEP, _F2)
    current = (
        motion
        - force
        + params.kd_a_s_per_rad * (velocity_d - measurement.velocity_rad_s)
        + params.kp_a_per_rad * (angle_d - measurement.angle_rad)
    )
    cap = params.current_cap_a
    return min(max(current, -cap), cap), AdmittanceState(angle_d, velocity_d), acc_d
