"""One Theradrive tracking trial: the three 1 kHz loops of Fig. 5 of seed 004 around the device.

Each `tick`: read the encoder and load cell → estimate the crank velocity → show the target to
the patient → RMS error over 3 s and the adaptive loop → assist/resist field → impedance PID →
motor current → one control period of physics → safety checks → one telemetry row.

The crank velocity (for the friction feedforward, the assistive damper and the velocity cap) is
the backward difference of the quantised encoder angle through a first-order low-pass filter
(`velocity_filter_hz`, 30 Hz by default; the paper is silent, its encoder board filters digitally).
"""

from __future__ import annotations

import math

import numpy as np

from devices.base import TrialOutcome, TrialProgram
from devices.theradrive.adaptive import (
    AdaptiveParams,
    Mode,
    RmsWindow,
    adapt_step,
    workspace_mean_stiffness,
)
from devices.theradrive.field import FieldParams, field_torque_nm, stiffness_at
from devices.theradrive.impedance import PidMeasurement, PidParams, pid_initial_state, pid_step
from devices.theradrive.sim import TheradriveSim
from devices.theradrive.tracking import TrackingTrajectory
from gym_core.errors import SafetyError

__all__ = ["TELEMETRY_CHANNELS", "TheradriveTrialProgram"]

#: Telemetry columns, in row order.
TELEMETRY_CHANNELS = (
    "time_s",
    "desired_angle_rad",
    "crank_angle_rad",
    "tracking_error_rad",
    "crank_velocity_rad_s",
    "patient_tangential_force_n",
    "patient_radial_force_n",
    "motor_current_a",
    "commanded_force_n",
    "stiffness_at_ee_nm_per_rad",
    "rms_error_3s_rad",
    "workspace_mean_stiffness_nm_per_rad",
    "limiter_torque_nm",
    "limiter_deflection_rad",
)
_SEGMENT_S = 30.0  # first / last 30 s metrics of §4.1 of seed 004


class TheradriveTrialProgram(TrialProgram):
    """A tracking trial in one of the four modes of Table 2 of seed 004."""

    telemetry_channels = TELEMETRY_CHANNELS

    def __init__(
        self,
        device: TheradriveSim,
        *,
        mode: Mode,
        trajectory: TrackingTrajectory,
        duration_s: float,
        nodes: tuple[float, ...],
        pid: PidParams,
        field: FieldParams,
        adaptive: AdaptiveParams,
        velocity_limit_rad_s: float,
        velocity_filter_hz: float = 30.0,
    ) -> None:
        self._device = device
        self._mode = mode
        self._trajectory = trajectory
        self._period_s = device.control_period_s
        self._total_ticks = round(duration_s / self._period_s)
        self._nodes = nodes
        self._initial_nodes = nodes
        self._pid, self._field, self._adaptive = pid, field, adaptive
        self._pid_state = pid_initial_state()
        self._field_on = mode != "zero_impedance"
        self._adapting = mode in ("adaptive_spring", "position_adaptive")
        self._velocity_limit = velocity_limit_rad_s
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_filter_hz * self._period_s)
        self._rms = RmsWindow(window_s=adaptive.window_s, period_s=self._period_s)
        self._last_segment = RmsWindow(window_s=_SEGMENT_S, period_s=self._period_s)
        self._row = np.zeros(len(TELEMETRY_CHANNELS))
        self._command_buffer = np.zeros(1)
        self._tick = 0
        self._previous_angle = float(device.measure()[0])
        self._velocity = 0.0
        self._aborted = False
        self._stats = [0.0] * 6  # sum e², first-30-s sum e², on-target ticks, peaks |i|, |F|, |T|

    def tick(self) -> np.ndarray:
        """Run one control period and return the telemetry row (see TELEMETRY_CHANNELS)."""
        if self.done:
            raise RuntimeError("tick() called on a finished trial")
        device, row = self._device, self._row
        measurement = device.measure()
        angle, patient_force = float(measurement[0]), float(measurement[1])
        time_s = self._tick * self._period_s
        raw_velocity = (angle - self._previous_angle) / self._period_s
        self._previous_angle = angle
        self._velocity += self._alpha * (raw_velocity - self._velocity)
        desired, desired_rate = self._trajectory.at(time_s)
        device.show_target(desired, desired_rate)
        error = angle - desired
        rms = self._rms.push(error)
        if self._adapting:
            self._nodes = adapt_step(self._nodes, angle, rms, self._adaptive)
        stiffness = stiffness_at(self._nodes, angle) if self._field_on else 0.0
        torque = field_torque_nm(stiffness, error, self._velocity - desired_rate, self._field)
        force_command = torque / self._field.crank_radius_m
        # The load cell gives the patient's force on the handle; the loop controls the robot's.
        current, self._pid_state = pid_step(
            self._pid_state,
            PidMeasurement(force_command, -patient_force, self._velocity),
            self._pid,
        )
        self._command_buffer[0] = current
        device.apply(self._command_buffer)
        device.advance()
        self._tick += 1
        self._check_safety(current)
        self._accumulate(time_s, error, current, patient_force)
        row[0], row[1], row[2], row[3] = time_s, desired, angle, error
        row[4], row[5], row[6], row[7] = self._velocity, patient_force, measurement[2], current
        row[8], row[9], row[10] = force_command, stiffness, rms
        row[11] = workspace_mean_stiffness(self._nodes)
        row[12], row[13] = device.limiter_torque_nm, device.limiter_deflection_rad
        return row

    def _check_safety(self, current_a: float) -> None:
        device = self._device
        if device.limiter_disengaged:
            self._abort()
            raise SafetyError(
                "torque_limiter_disengaged",
                f"limiter deflection exceeded {device.params.limiter.max_deflection_rad:.4f} rad "
                f"(setting {device.params.limiter.torque_limit_nm:.1f} N·m) at "
                f"t = {device.time_s:.3f} s",
            )
        if not abs(self._velocity) <= self._velocity_limit:  # a NaN encoder reading fails too
            self._abort()
            raise SafetyError(
                "velocity_limit",
                f"crank speed {abs(self._velocity):.2f} rad/s above the cap "
                f"{self._velocity_limit:.2f} rad/s at t = {device.time_s:.3f} s",
            )
        if abs(current_a) > device.params.current_limit_a + 1e-9:
            self._abort()
            raise SafetyError(
                "motor_current_limit",
                f"commanded {current_a:.2f} A, limit {device.params.current_limit_a:.2f} A",
            )

    def _abort(self) -> None:
        self._aborted = True
        self._device.enter_safe_state()

    def _accumulate(self, time_s: float, error: float, current: float, force: float) -> None:
        stats, square = self._stats, error * error
        stats[0] += square
        if time_s < _SEGMENT_S:
            stats[1] += square
        if abs(error) <= 0.5 * self._adaptive.target_rms_rad:
            stats[2] += 1.0
        stats[3] = max(stats[3], abs(current))
        stats[4] = max(stats[4], abs(force))
        stats[5] = max(stats[5], abs(self._device.limiter_torque_nm))
        self._last_segment.push(error)

    @property
    def done(self) -> bool:
        """True once the trial has run its duration (or was aborted)."""
        return self._aborted or self._tick >= self._total_ticks

    @property
    def stiffness_nodes_nm_per_rad(self) -> tuple[float, ...]:
        """Current 17 stiffness nodes of the field."""
        return self._nodes

    def outcome(self) -> TrialOutcome:
        """Metrics so far and the stiffness map to resume from."""
        ticks = max(self._tick, 1)
        stats = self._stats
        first_ticks = max(min(ticks, round(_SEGMENT_S / self._period_s)), 1)
        metrics = {
            "duration_s": self._tick * self._period_s,
            "rms_error_rad": math.sqrt(stats[0] / ticks),
            "rms_error_first_30s_rad": math.sqrt(stats[1] / first_ticks),
            "rms_error_last_30s_rad": self._last_segment.value,
            "time_on_target_fraction": stats[2] / ticks,
            "mean_stiffness_nm_per_rad": workspace_mean_stiffness(self._nodes),
            "peak_motor_current_a": stats[3],
            "peak_patient_force_n": stats[4],
            "peak_limiter_torque_nm": stats[5],
        }
        learned = self._nodes if self._adapting else self._initial_nodes
        return TrialOutcome(
            metrics=metrics,
            learned_state={"stiffness_nodes_nm_per_rad": list(learned)},
            success=not self._aborted and self._tick >= self._total_ticks,
        )
