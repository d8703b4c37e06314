"""Safety surveillance of seed 000 §II-C: every check that freezes the robot, pure numpy.

`check(measurement, ...)` returns "" or the reason tag of the first trigger: the therapist's and
the patient's e-stops, the hardware watchdog having frozen the device, F/T sensor failure
(non-finite, beyond the sensor's range, or a reading stuck for `stuck_periods`), an encoder
jump (more than the drive can move in one period), a joint velocity cap, a motor-current
(torque) cap, and the loop watchdog (a control period that took longer than `loop_timeout_s`
of wall time: the computer stalled). The program raises `SafetyError(reason, ...)` and the
device is frozen with all four brakes on. Every comparison is written so that NaN breaches it.

The torque cap reads the current commanded to each amplifier. The controllers clamp their
demand to `current_cap_a` ("limit the maximal torque output", §II-C), so a command beyond the
cap (or NaN) means a controller bypassed its clamp and trips at once; what the clamp hides is a
controller that demands more than the cap for long, and that shows as a command pinned at the
cap: `saturation_periods` periods in a row trip "torque_limit". A saturated drive no longer
follows its controller (the tool-change PID is off its path, the admittance loop no longer
renders the task: the patient or an obstacle overpowers the robot, or the loop diverged). In
trials like the seed-000 protocol's no current reaches its cap at all (48 trials at Diff
0.1-4 with tool changes, measured), so 250 periods (0.25 s) leave brief saturation free and
stop a drive pushing at full torque for a quarter of a second.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["SafetyParams", "Surveillance"]


class SafetyParams(BaseModel):
    """Limits (ours; the paper names the checks, not their values)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    velocity_cap: tuple[float, float, float, float] = (0.5, 6.0, 6.0, 8.0)
    current_cap_a: tuple[float, float, float, float] = (6.0, 6.0, 6.0, 5.0)
    force_range_n: float = Field(580.0, gt=0.0)
    torque_range_nm: float = Field(20.0, gt=0.0)
    encoder_jump: tuple[float, float, float, float] = (0.01, 0.05, 0.05, 0.05)
    stuck_periods: int = Field(200, gt=1)
    saturation_periods: int = Field(250, gt=0)
    loop_timeout_s: float = Field(1.0, gt=0.0)


class Surveillance:
    """Stateful monitor (previous readings, stuck counter); one `check` per period."""

    def __init__(self, params: SafetyParams, first: np.ndarray) -> None:
        self.params = params
        self._previous = np.asarray(first[:10], dtype=float).tolist()
        self._stuck = 0
        self._saturated = [0, 0, 0, 0]
        self._caps_v = params.velocity_cap
        self._caps_i = params.current_cap_a
        self._jump = params.encoder_jump

    def check(
        self, m: np.ndarray, velocity: np.ndarray, current: np.ndarray, wall_period_s: float
    ) -> str:
        """Reason tag of the first trigger, or "" when all is well (scalar code: ~1 kHz)."""
        p, values = self.params, m.tolist()
        if values[13] > 0.5:
            return "therapist_estop"
        if values[14] > 0.5:
            return "patient_estop"
        if values[15] > 0.5:
            return "hardware_watchdog"
        if not wall_period_s <= p.loop_timeout_s:
            return "loop_watchdog"
        ft = values[4:10]
        previous = self._previous
        f_range, t_range = p.force_range_n, p.torque_range_nm
        if not (
            abs(ft[0]) <= f_range
            and abs(ft[1]) <= f_range
            and abs(ft[2]) <= f_range
            and abs(ft[3]) <= t_range
            and abs(ft[4]) <= t_range
            and abs(ft[5]) <= t_range
        ):
            return "ft_sensor_failure"  # also catches NaN (every comparison is False)
        self._stuck = self._stuck + 1 if ft == previous[4:10] else 0
        if self._stuck >= p.stuck_periods:
            return "ft_sensor_failure"
        jump = self._jump
        for j in range(4):
            if not abs(values[j] - previous[j]) <= jump[j]:
                return "encoder_failure"
        self._previous = values[:10]
        caps_v, caps_i, saturated = self._caps_v, self._caps_i, self._saturated
        v, i = velocity.tolist(), current.tolist()
        for j in range(4):
            if not abs(v[j]) <= caps_v[j]:
                return "velocity_limit"
            if not abs(i[j]) <= caps_i[j]:
                return "torque_limit"
            saturated[j] = saturated[j] + 1 if abs(i[j]) >= caps_i[j] else 0
            if saturated[j] >= p.saturation_periods:
                return "torque_limit"
        return ""
