"""MuJoCo simulation of the Haptic Theradrive with the simulated patient's arm (seed 004).

Command layout (`apply`): ``[motor_current_a]``, clamped by the amplifier's current limit.
Measurement layout (`measure`): ``[crank_angle_rad, patient_tangential_force_n,
patient_radial_force_n, motor_current_a]``: the crank angle from the 1000-line encoder with ×4
decoding (4000 counts per revolution, index at the vertical crank), and the force the patient
applies to the handle from the crank-handle load cell, tangential (positive towards increasing
crank angle) and radial (positive outwards).

Drivetrain (§2.1 of seed 004): k_T = 0.155 N·m/A through a 40:1 planetary gearbox, 6.2 N·m/A at
the gearbox output, which is coupled to the crank only through the compliant torque limiter
(`devices.theradrive.limiter`), computed here every physics substep and applied with
`qfrc_applied` (+T on the crank, −T on the gearbox output). Choices where the paper is silent:
* armature inertia of the treadmill motor 1.0e-4 kg·m² (gearbox included), reflected ×40² to
  0.16 kg·m² at the output. A slim 2-pole armature of about 1 kg and 4.5 cm diameter has
  ½·m·r² ≈ 2.5e-4 kg·m²; we take the lower value because the paper's impedance gains, tuned on
  the real robot, are unstable with the simulated arm for 2.5e-4 and above: PI force control
  renders J·s² / (k_d'·s² + (1 + k_p')·s + k_i') at the handle (primes: gains × 6.2 N·m/A / r),
  whose real part is negative (an active, energy-injecting impedance) below sqrt(k_i'/k_d'),
  and the arm's damping has to exceed it. At 1.0e-4 the healthy zero-impedance RMS error is
  close to the paper's 0.058 rad;
* viscous drag of motor and gearbox 0.5 N·m·s/rad at the output (about 3e-4 N·m·s/rad at the
  motor, the order of a treadmill motor's no-load loss of ~200 W at 8000 rpm);
* Coulomb friction of the drivetrain 0.616 A × 6.2 N·m/A = 3.82 N·m at the output (MuJoCo
  `frictionloss` on the output joint), the value the paper's feedforward cancels;
* amplifier current limit 8 A (49.6 N·m at the output): just above the limiter's largest
  setting (48.2 N·m), so the mechanical limiter, not the amplifier, bounds the torque on the
  patient, as §2.1 describes. The amplifier is a current source, so back EMF is not modelled;
* load-cell noise 0.05 N (standard deviation, white), drawn from the generator given to `reset`.

The patient's arm torques (eq. 11) are computed once per control period and held for its
substeps, like the 1 kHz loop of the paper's Simulink model. The device has no brake (the paper's
robot has none): `enter_safe_state` zeroes the motor current and latches it off until `reset`.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from devices.base import Device, whole_substeps
from devices.jit import mirror
from devices.theradrive.limiter import LimiterParams
from devices.theradrive.patient import ArmGeometry, PatientParams, arm_inverse_rad, hand_on_crank_m
from devices.theradrive.tick import (
    DEVICE_STATE_SIZE,
    LIMITER_DISENGAGED,
    LIMITER_TORQUE,
    advance_period,
)
from gym_core.errors import PhysicsError

__all__ = ["MODEL_PATH", "TheradriveSim", "TheradriveSimParams"]

#: The MJCF model of the robot and the patient's arm.
MODEL_PATH = Path(__file__).with_name("theradrive.xml")

_NOISE_BLOCK = 4096
_MAX_SPEED_RAD_S = 1.0e3


class TheradriveSimParams(BaseModel):
    """Physical parameters of the simulated robot (see the module docstring for the choices)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    physics_timestep_s: float = Field(0.0005, gt=0.0)
    control_period_s: float = Field(0.001, gt=0.0)
    torque_constant_nm_per_a: float = Field(0.155, gt=0.0)
    gear_ratio: float = Field(40.0, gt=0.0)
    motor_inertia_kg_m2: float = Field(1.0e-4, gt=0.0)
    friction_torque_nm: float = Field(0.616 * 0.155 * 40.0, ge=0.0)
    viscous_damping_nm_s_per_rad: float = Field(0.5, ge=0.0)
    current_limit_a: float = Field(8.0, gt=0.0)
    encoder_counts_per_rev: int = Field(4000, gt=0)
    load_cell_noise_n: float = Field(0.05, ge=0.0)
    limiter: LimiterParams = LimiterParams()


class TheradriveSim(Device):
    """The Haptic Theradrive and a simulated patient arm in MuJoCo (layouts in module docstring)."""

    #: Length of the `apply` command (not in the `Device` ABC; `check_device` reads it).
    command_size = 1

    def __init__(
        self, params: TheradriveSimParams | None = None, *, patient: PatientParams | None = None
    ) -> None:
        self.params = params or TheradriveSimParams()
        self._substeps = whole_substeps(
            self.params.control_period_s, self.params.physics_timestep_s
        )
        self.control_period_s = self.params.control_period_s
        self._model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
        self._data = mujoco.MjData(self._model)
        self._bad_accelerations = self._data.warning[mujoco.mjtWarning.mjWARN_BADQACC]
        self._configure_model()
        # MuJoCo 4 caches constant mass-matrix entries (dof_M0) at compile time: recompute them
        # after overwriting the armature, or the change is silently ignored.
        mujoco.mj_setConst(self._model, self._data)
        self.patient = patient or PatientParams()
        self._measurement = np.zeros(4)
        self._rng = np.random.default_rng(0)
        self._noise = np.zeros(_NOISE_BLOCK)
        self._noise_index = 0
        # What `advance_period` reads and writes, built once (MjData's arrays never move).
        data = self._data
        self._physics = (self._model._address, data._address)
        self._arrays = (data.qpos, data.qvel, data.qfrc_applied, data.ctrl, data.sensordata)
        self._period_input = np.zeros(5)  # target angle and rate, current, load-cell noise x2
        self._device_state = np.zeros(DEVICE_STATE_SIZE)
        self.reset(rng=np.random.default_rng(0))

    def _configure_model(self) -> None:
        model, p = self._model, self.params
        model.opt.timestep = p.physics_timestep_s
        rotor = model.joint("rotor")
        crank = model.joint("crank")
        self._rotor_q, self._rotor_v = int(rotor.qposadr[0]), int(rotor.dofadr[0])
        self._crank_q, self._crank_v = int(crank.qposadr[0]), int(crank.dofadr[0])
        model.dof_armature[self._rotor_v] = p.motor_inertia_kg_m2 * p.gear_ratio**2
        model.dof_frictionloss[self._rotor_v] = p.friction_torque_nm
        model.dof_damping[self._rotor_v] = p.viscous_damping_nm_s_per_rad
        motor = model.actuator("motor").id
        model.actuator_gear[motor, 0] = p.torque_constant_nm_per_a * p.gear_ratio
        model.actuator_ctrlrange[motor] = (-p.current_limit_a, p.current_limit_a)
        self._motor = motor
        self._shoulder_act = model.actuator("shoulder_torque").id
        self._elbow_act = model.actuator("elbow_torque").id
        self._shoulder_q = int(model.joint("shoulder").qposadr[0])
        self._elbow_q = int(model.joint("elbow").qposadr[0])
        self._shoulder_v = int(model.joint("shoulder").dofadr[0])
        self._elbow_v = int(model.joint("elbow").dofadr[0])
        self.crank_range_rad = tuple(float(x) for x in model.jnt_range[crank.id])
        self._load_cell = model.sensor("load_cell").adr[0]
        self._encoder_step_rad = 2.0 * math.pi / p.encoder_counts_per_rev
        self._address = np.array(
            [
                self._rotor_q, self._crank_q, self._rotor_v, self._crank_v,
                self._shoulder_q, self._elbow_q, self._shoulder_v, self._elbow_v,
                self._shoulder_act, self._elbow_act, self._motor, self._load_cell,
            ],
            dtype=np.int64,
        )  # fmt: skip
        limiter = p.limiter
        self._device_record = mirror(
            limiter,
            preload_n=limiter.preload_n,
            max_deflection_rad=limiter.max_deflection_rad,
            encoder_step_rad=self._encoder_step_rad,
            max_speed_rad_s=_MAX_SPEED_RAD_S,
        )
        self.arm_geometry = self._read_geometry()
        self._arm_record = mirror(self.arm_geometry)

    def _read_geometry(self) -> ArmGeometry:
        model = self._model
        shoulder = model.body("upper_arm").pos
        upper = float(model.body("forearm").pos[0])
        forearm = float(model.site("hand").pos[0])
        radius = float(model.body("handle").pos[1])
        return ArmGeometry(float(shoulder[0]), float(shoulder[1]), upper, forearm, radius)

    def reset(self, *, rng: np.random.Generator) -> None:
        """Crank vertical and at rest, limiter engaged at zero deflection, current off."""
        model, data = self._model, self._data
        mujoco.mj_resetData(model, data)
        x, y = hand_on_crank_m(0.0, self.arm_geometry.crank_radius_m)
        shoulder, elbow = arm_inverse_rad(x, y, self.arm_geometry)
        data.qpos[self._shoulder_q] = shoulder
        data.qpos[self._elbow_q] = elbow
        mujoco.mj_forward(model, data)
        self._rng = rng
        self._refill_noise()
        self._current_a = 0.0
        self._target = (0.0, 0.0)
        self._device_state[:] = 0.0
        self.safe_state = False
        self._period(substeps=0)  # the sensors at rest

    def _refill_noise(self) -> None:
        self._noise = self.params.load_cell_noise_n * self._rng.standard_normal(_NOISE_BLOCK)
        self._noise_index = 0

    def measure(self) -> np.ndarray:
        """Sensor readings (layout in the module docstring); valid until the next `advance`."""
        return self._measurement

    def apply(self, command: np.ndarray) -> None:
        """Set the motor current in A for the next control period (amplifier-clamped)."""
        if len(command) != 1:
            raise ValueError(f"command must have 1 element [motor_current_a], got {len(command)}")
        current = float(command[0])
        if not math.isfinite(current):
            raise ValueError(f"motor current must be finite, got {current}")
        if self.safe_state:
            current = 0.0
        limit = self.params.current_limit_a
        self._current_a = min(max(current, -limit), limit)

    def show_target(self, angle_rad: float, rate_rad_s: float) -> None:
        """Show the desired crank angle to the simulated patient (the task display of §2.4.2)."""
        self._target = (angle_rad, rate_rad_s)

    def advance(self) -> None:
        """One control period: patient torques (eq. 11), then substeps with the limiter torque."""
        self._period(self._substeps)

    def _period(self, substeps: int) -> None:
        if self._noise_index + 2 > _NOISE_BLOCK:
            self._refill_noise()
        index, given = self._noise_index, self._period_input
        given[0], given[1] = self._target
        given[2], given[3], given[4] = self._current_a, self._noise[index], self._noise[index + 1]
        self._noise_index = index + 2
        diverged = advance_period(
            *self._physics, substeps, *self._arrays, self._address, self._patient,
            self._arm_gains, self._arm_record, self._device_record, given,
            self._device_state, self._measurement,
        )  # fmt: skip
        if diverged:
            raise PhysicsError(
                f"simulation diverged at t = {self._data.time:.4f} s: expected finite crank "
                f"and rotor states below {_MAX_SPEED_RAD_S}, got {diverged}"
            )
        if self._bad_accelerations.number:
            raise PhysicsError(f"MuJoCo reported bad accelerations at t = {self._data.time:.4f} s")

    @property
    def limiter_disengaged(self) -> bool:
        """True once the limiter's follower has left the cam (latched until `reset`)."""
        return bool(self._device_state[LIMITER_DISENGAGED])

    @property
    def limiter_torque_nm(self) -> float:
        """The limiter's torque on the crank in the last physics substep, in N·m."""
        return float(self._device_state[LIMITER_TORQUE])

    @property
    def patient(self) -> PatientParams:
        """The simulated patient driving the crank."""
        return self._patient_params

    @patient.setter
    def patient(self, params: PatientParams) -> None:
        self._patient_params = params
        self._patient = mirror(params)
        self._arm_gains = mirror(params.gains)

    def enter_safe_state(self) -> None:
        """Zero the motor current and keep it off until `reset` (no brake); idempotent."""
        self.safe_state = True
        self._current_a = 0.0
        self._data.ctrl[self._motor] = 0.0
        self._measurement[3] = 0.0

    @property
    def physics(self) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
        """The MuJoCo model, its data and the physics substeps per control period (for the
        benchmarks' bare `mj_step` baseline; the station never steps them itself)."""
        return self._model, self._data, self._substeps

    @property
    def time_s(self) -> float:
        """Simulated time since `reset`, in seconds."""
        return float(self._data.time)

    @property
    def crank_angle_rad(self) -> float:
        """True (unquantised) crank angle, for analysis."""
        return float(self._data.qpos[self._crank_q])

    @property
    def limiter_deflection_rad(self) -> float:
        """Gearbox-output angle minus crank angle."""
        qpos = self._arrays[0]  # read every tick: `data.qpos` would build a new array object
        return float(qpos[self._rotor_q] - qpos[self._crank_q])
