"""MuJoCo simulation of the Pneu-WREX orthosis with the patient's arm at the cuff (seed 002).

Command layout (`apply`): ``[fx_n, fy_n, fz_n]``, the desired robot force at the cuff in the
shoulder frame of Fig. 3; each axis saturates at `force_limit_n` (seed 002: "upwards of 40 N";
we take 60 N so a 40 N arm can be lifted with margin for the feedback terms) and reaches the arm
through the first-order pneumatic lag of 6 Hz bandwidth (section II-A of seed 002).
Measurement layout (`measure`): ``[x_m, y_m, z_m, vx_m_s, vy_m_s, vz_m_s, fx_n, fy_n, fz_n]``:
hand position and velocity, and the force the actuators deliver (the paper reads it from the
pressure transducers).

The patient's arm is passive here (weight and tone, see `devices.pneu_wrex.patient`): its force
and the patient's voluntary force are computed once per control period and held over the
physics substeps. The voluntary force is the seated patient's (`seat_patient`), reacting to the
cursor the task screen shows (`show_cursor`), as on a real robot; or one set directly
(`set_human_force`) when no patient is seated. `enter_safe_state` zeroes the command (zero
assistance, the orthosis still balances its own weight) and latches it until `reset`.

A period is one compiled call (`devices.pneu_wrex.tick.advance_period`) over arrays built once:
MjData's own (they never move), the work array that holds the measurement, the patient's force
and state, and the seated patient's motor-noise draws, taken from its generator in blocks.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from devices.base import Device, whole_substeps
from devices.jit import mirror
from devices.pneu_wrex.patient import ArmParams, PatientParams, initial_patient_state
from devices.pneu_wrex.protocols import HOME_M
from devices.pneu_wrex.tick import (
    DEVICE_WORK_SIZE,
    DIVERGED,
    DRAW,
    EFFORT,
    HUMAN,
    MEASUREMENT,
    NEEDS_DRAWS,
    NOISE,
    PATIENT_INPUT,
    SEATED,
    advance_period,
    read_measurement,
)
from gym_core.errors import PhysicsError

__all__ = ["MODEL_PATH", "PneuWrexSim", "PneuWrexSimParams"]

#: The MJCF model of the orthosis and the patient's arm.
MODEL_PATH = Path(__file__).with_name("pneu_wrex.xml")

# Normal draws taken from the patient's generator at a time (three per active period). A
# Generator's normals come out the same drawn one block or three at a time.
_DRAW_BLOCK = 3 * 4096
_NO_PATIENT = PatientParams()


def _index(addresses: list[int]) -> slice | np.ndarray:
    """A slice when the addresses are consecutive (a view, several times cheaper per tick)."""
    first = addresses[0]
    if addresses == list(range(first, first + len(addresses))):
        return slice(first, first + len(addresses))
    return np.array(addresses)


class PneuWrexSimParams(BaseModel):
    """Physical parameters of the simulated orthosis (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    physics_timestep_s: float = Field(0.0005, gt=0.0)
    control_period_s: float = Field(0.001, gt=0.0)
    force_limit_n: float = Field(60.0, gt=0.0)
    bandwidth_hz: float = Field(6.0, gt=0.0)
    orthosis_mass_kg: float = Field(1.0, gt=0.0)
    joint_damping_n_s_per_m: float = Field(0.5, ge=0.0)


class PneuWrexSim(Device):
    """Pneu-WREX and a patient arm in MuJoCo (layouts in the module docstring)."""

    #: Length of the command vector of `apply` (fx, fy, fz).
    command_size = 3

    def __init__(self, params: PneuWrexSimParams | None = None, *, arm: ArmParams | None = None):
        self.params = params or PneuWrexSimParams()
        self._substeps = whole_substeps(
            self.params.control_period_s, self.params.physics_timestep_s
        )
        self.control_period_s = self.params.control_period_s
        self._model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
        self._data = mujoco.MjData(self._model)
        self._joints = [self._model.joint(name) for name in ("x", "y", "z")]
        qadr = [int(j.qposadr[0]) for j in self._joints]
        vadr = [int(j.dofadr[0]) for j in self._joints]
        act = [self._model.actuator(n).id for n in ("fx", "fy", "fz")]
        self._qadr, self._vadr, self._act = _index(qadr), _index(vadr), _index(act)
        #: Mechanical workspace stops (joint ranges), rows x, y, z: (lower_m, upper_m).
        self.workspace_m = np.array([self._model.jnt_range[j.id] for j in self._joints])
        # What `advance_period` reads and writes, built once (MjData's arrays never move).
        data = self._data
        self._physics = (self._model._address, data._address, self._substeps)
        self._arrays = (data.qpos, data.qvel, data.qfrc_applied, data.actuator_force)
        self._ctrl = data.ctrl  # each `data.ctrl` builds a new array object: 0.15 us a tick
        self._address = np.array(qadr + vadr + act, dtype=np.int64)
        self._work = np.zeros(DEVICE_WORK_SIZE)
        self._measurement = self._work[MEASUREMENT]
        self._human_force_n = self._work[HUMAN]
        # What the patient sees and feels: [x (3), x' (3), x_d (3), x_d' (3)].
        self._patient_input = self._work[PATIENT_INPUT]
        self._patient: PatientParams | None = None
        self._patient_rng = np.random.default_rng(0)
        self._draws = np.zeros(0)
        self._patient_active = False
        self._safe = False
        #: Where `reset` puts the hand (shoulder frame, m); the driver sets a protocol's start.
        self.start_m: tuple[float, float, float] = HOME_M  # the protocols' home position
        self.set_arm(arm or ArmParams())
        self._configure_model()
        self.reset(rng=np.random.default_rng(0))

    def _configure_model(self) -> None:
        model, p = self._model, self.params
        model.opt.timestep = p.physics_timestep_s
        lag_s = 1.0 / (2.0 * math.pi * p.bandwidth_hz)
        model.actuator_dynprm[self._act, 0] = lag_s
        model.actuator_ctrlrange[self._act] = (-p.force_limit_n, p.force_limit_n)
        model.body("orthosis").mass[0] = p.orthosis_mass_kg
        model.dof_damping[self._vadr] = p.joint_damping_n_s_per_m
        mujoco.mj_setConst(model, self._data)

    def set_arm(self, arm: ArmParams) -> None:
        """Attach a patient's arm: its effective inertia at the cuff, weight and tone."""
        self.arm = arm
        self._model.body("cuff").mass[0] = arm.arm_mass_kg
        mujoco.mj_setConst(self._model, self._data)
        self._mirror_patient()

    def seat_patient(self, params: PatientParams, *, seed: int) -> None:
        """Seat the simulated patient of `devices.pneu_wrex.patient` until the next `reset`."""
        self._patient = params
        state = initial_patient_state(seed)
        work = self._work
        work[EFFORT], work[NOISE] = state.effort_n, state.noise_n
        work[SEATED] = 1.0
        self._patient_rng = state.rng
        self._draw()
        self._mirror_patient()

    def _mirror_patient(self) -> None:
        # One record for `advance_period`: the patient's constants (a default patient's when
        # none is seated: then they are not read) and the arm's.
        patient = _NO_PATIENT if self._patient is None else self._patient
        self._record = mirror(patient.constants, **self.arm.record_fields())

    def _draw(self) -> None:
        self._draws = self._patient_rng.standard_normal(_DRAW_BLOCK)
        self._work[DRAW] = 0.0

    def show_cursor(self, reference: np.ndarray, *, active: bool) -> None:
        """The task screen's cursor, ``[x_d (3), x_d' (3)]`` (m, m/s), for the next period;
        `active`: the patient is asked to follow it (not relaxed)."""
        self._patient_input[6:12] = reference[:6]
        self._patient_active = active

    @property
    def human_force_n(self) -> np.ndarray:
        """The patient's voluntary force at the cuff during the last period (N)."""
        return self._human_force_n

    def set_human_force(self, force_n: np.ndarray) -> None:
        """Voluntary force of the patient at the cuff for the next control period (N)."""
        self._human_force_n[:] = force_n

    def reset(self, *, rng: np.random.Generator) -> None:
        """Hand at rest at `start_m`, actuators unpressurised, command zero.

        The simulation itself draws no random numbers (noise lives in the patient model).
        """
        del rng
        model, data = self._model, self._data
        mujoco.mj_resetData(model, data)
        data.qpos[self._qadr] = self.start_m
        mujoco.mj_forward(model, data)
        self._human_force_n[:] = 0.0
        self._patient = None
        self._work[SEATED] = 0.0
        self._mirror_patient()
        self._safe = False
        read_measurement(
            data.qpos, data.qvel, data.actuator_force, self._address, self._measurement
        )

    def measure(self) -> np.ndarray:
        """``[x, y, z, vx, vy, vz, fx, fy, fz]`` as of now (valid until the next `advance`)."""
        return self._measurement

    def apply(self, command: np.ndarray) -> None:
        """Desired robot force [fx, fy, fz] (N); ignored in the safe state."""
        if not self._safe:
            self._ctrl[self._act] = command

    def advance(self) -> None:
        """One control period: arm and human forces held, physics substeps, NaN check."""
        status = advance_period(
            *self._physics, self._data.time, *self._arrays, self._address, self._work,
            self._draws, self._record, self._patient_active,
        )  # fmt: skip
        if status:
            self._after_period(status)

    def _after_period(self, status: int) -> None:
        if status & NEEDS_DRAWS:
            self._draw()
        if status & DIVERGED:
            raise PhysicsError(
                f"simulation diverged at t = {self._data.time:.4f} s: {self._measurement}"
            )

    def enter_safe_state(self) -> None:
        """Zero assistance (command and pressurised force vented to zero); idempotent."""
        self._safe = True
        self._ctrl[self._act] = 0.0
        self._data.act[:] = 0.0

    @property
    def physics(self) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
        """The MuJoCo model, its data and the physics substeps per control period (for the
        benchmarks' bare `mj_step` baseline; the station never steps them itself)."""
        return self._model, self._data, self._substeps

    @property
    def time_s(self) -> float:
        """Simulated time since `reset` (s)."""
        return float(self._data.time)
