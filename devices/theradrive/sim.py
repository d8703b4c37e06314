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
from devices.theradrive.limiter import LimiterParams, limiter_torque_nm
from devices.theradrive.patient import (
    ArmGeometry,
    PatientParams,
    arm_inverse_rad,
    arm_joint_rates,
    hand_on_crank_m,
    pd_torques_nm,
    perturb_angle_rad,
    perturb_rate,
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
        self._configure_model()
        # MuJoCo 4 caches constant mass-matrix entries (dof_M0) at compile time: recompute them
        # after overwriting the armature, or the change is silently ignored.
        mujoco.mj_setConst(self._model, self._data)
        self.patient = patient or PatientParams()
        self._measurement = np.zeros(4)
        self._rng = np.random.default_rng(0)
        self._noise = np.zeros(_NOISE_BLOCK)
        self._noise_index = 0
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
        limiter = p.limiter
        self._limiter_args = (
            limiter.preload_n,
            limiter.cam_coefficient_m_per_rad2,
            limiter.spring_stiffness_n_per_m,
            limiter.max_deflection_rad,
        )
        self.arm_geometry = self._read_geometry()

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
        self.limiter_disengaged = False
        self.limiter_torque_nm = 0.0
        self.safe_state = False
        self._update_measurement()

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
        data = self._data
        torque_shoulder, torque_elbow = self._patient_torques()
        data.ctrl[self._shoulder_act] = torque_shoulder
        data.ctrl[self._elbow_act] = torque_elbow
        data.ctrl[self._motor] = self._current_a
        qpos, qfrc = data.qpos, data.qfrc_applied
        preload, a, k, max_rad = self._limiter_args
        for _ in range(self._substeps):
            if self.limiter_disengaged:
                torque = 0.0
            else:
                deflection = qpos[self._rotor_q] - qpos[self._crank_q]
                if abs(deflection) > max_rad:
                    self.limiter_disengaged = True
                torque = limiter_torque_nm(
                    deflection, preload_n=preload, a_m_per_rad2=a, k_n_per_m=k, max_rad=max_rad
                )
            qfrc[self._crank_v] = torque
            qfrc[self._rotor_v] = -torque
            mujoco.mj_step(self._model, data)
        self.limiter_torque_nm = float(torque)
        self._check_physics()
        self._update_measurement()

    def _patient_torques(self) -> tuple[float, float]:
        patient, geo, data = self.patient, self.arm_geometry, self._data
        angle, rate = self._target
        a = patient.impairment_a
        target = perturb_angle_rad(angle, a, patient.impairment_b, patient.phase_rad)
        target_rate = perturb_rate(rate, a)
        x, y = hand_on_crank_m(target, geo.crank_radius_m)
        shoulder_des, elbow_des = arm_inverse_rad(x, y, geo)
        shoulder_rate_des, elbow_rate_des = arm_joint_rates(
            shoulder_des, elbow_des, target_rate, target, geo
        )
        qpos, qvel = data.qpos, data.qvel
        return pd_torques_nm(
            shoulder_des - qpos[self._shoulder_q],
            elbow_des - qpos[self._elbow_q],
            shoulder_rate_des - qvel[self._shoulder_v],
            elbow_rate_des - qvel[self._elbow_v],
            patient.gains,
        )

    def _check_physics(self) -> None:
        data = self._data
        for value in (data.qvel[self._crank_v], data.qvel[self._rotor_v], data.qpos[self._crank_q]):
            if not math.isfinite(value) or abs(value) > _MAX_SPEED_RAD_S:
                raise PhysicsError(
                    f"simulation diverged at t = {data.time:.4f} s: expected finite crank and "
                    f"rotor states below {_MAX_SPEED_RAD_S}, got {value}"
                )
        if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
            raise PhysicsError(f"MuJoCo reported bad accelerations at t = {data.time:.4f} s")

    def _update_measurement(self) -> None:
        data, out = self._data, self._measurement
        step = self._encoder_step_rad
        out[0] = round(data.qpos[self._crank_q] / step) * step
        if self._noise_index + 2 > _NOISE_BLOCK:
            self._refill_noise()
        index = self._noise_index
        sensor = data.sensordata
        # The load cell reads the crank's force on the handle; the patient's is its opposite.
        out[1] = sensor[self._load_cell] + self._noise[index]
        out[2] = -sensor[self._load_cell + 1] + self._noise[index + 1]
        self._noise_index = index + 2
        out[3] = self._current_a

    def enter_safe_state(self) -> None:
        """Zero the motor current and keep it off until `reset` (no brake); idempotent."""
        self.safe_state = True
        self._current_a = 0.0
        self._data.ctrl[self._motor] = 0.0
        self._measurement[3] = 0.0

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
        return float(self._data.qpos[self._rotor_q] - self._data.qpos[self._crank_q])
