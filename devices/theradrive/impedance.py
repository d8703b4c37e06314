"""Impedance PID with Coulomb-friction feedforward: the inner loop of §2.4.1 of seed 004.

Force command and force feedback in, motor current out, at 1 kHz:

    i = k_p·e + k_i·∫e dt + k_d·de/dt + i_ff·sign(v),   e = F_cmd − F_meas,

with the paper's gains k_p = 0.0760 A/N, k_i = 0.645 A/(N·s), k_d = 0.000897 A·s/N and the
feedforward 0.616 A times the sign of the end-effector velocity, which cancels the drivetrain's
Coulomb friction. `F` is the tangential force the robot applies to the patient's hand.

Choices where the paper is silent (documented, and reported by the experiment):
* Saturation at the amplifier current limit, with clamping anti-windup (conditional
  integration): the integrator is frozen whenever the unsaturated output is beyond the limit
  and the error would drive it further out. It keeps the integrator bounded when the patient
  holds the crank against a large force command, and costs nothing in the linear range.
* The derivative acts on the force error by backward difference (no filter: the simulated load
  cell is nearly noise-free and k_d is small), and is zero on the first tick.
* The velocity sign uses a dead band (`velocity_deadband_rad_s`) so encoder quantisation at
  rest does not chatter the ±0.616 A feedforward.
"""

from __future__ import annotations

from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["PidMeasurement", "PidParams", "PidState", "pid_initial_state", "pid_step"]


class PidParams(BaseModel):
    """Gains of the impedance PID (§2.4.1 of seed 004) and its saturation."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kp_a_per_n: float = Field(0.0760, ge=0.0)
    ki_a_per_n_s: float = Field(0.645, ge=0.0)
    kd_a_s_per_n: float = Field(0.000897, ge=0.0)
    feedforward_a: float = Field(0.616, ge=0.0)
    current_limit_a: float = Field(8.0, gt=0.0)
    velocity_deadband_rad_s: float = Field(0.02, ge=0.0)
    period_s: float = Field(0.001, gt=0.0)


class PidState(NamedTuple):
    """Integrator and previous error of the impedance PID."""

    integral_n_s: float
    previous_error_n: float
    has_previous: bool


class PidMeasurement(NamedTuple):
    """One tick's input: commanded and measured robot-on-hand force, end-effector velocity."""

    force_command_n: float
    force_measured_n: float
    velocity_rad_s: float


def pid_initial_state() -> PidState:
    """State at the start of a trial: empty integrator, no previous error."""
    return PidState(0.0, 0.0, False)


def pid_step(
    state: PidState, measurement: PidMeasurement, params: PidParams
) -> tuple[float, PidState]:
    """One 1 kHz tick of the impedance controller; returns (motor current in A, new state)."""
    error_n = measurement.force_command_n - measurement.force_measured_n
    dt = params.period_s
    derivative = (error_n - state.previous_error_n) / dt if state.has_previous else 0.0
    velocity = measurement.velocity_rad_s
    if velocity > params.velocity_deadband_rad_s:
        feedforward_a = params.feedforward_a
    elif velocity < -params.velocity_deadband_rad_s:
        feedforward_a = -params.feedforward_a
    else:
        feedforward_a = 0.0
    integral = state.integral_n_s + error_n * dt
    unsaturated_a = (
        params.kp_a_per_n * error_n
        + params.ki_a_per_n_s * integral
        + params.kd_a_s_per_n * derivative
        + feedforward_a
    )
    limit = params.current_limit_a
    if (unsaturated_a > limit and error_n > 0.0) or (unsaturated_a < -limit and error_n < 0.0):
        # Clamping anti-windup: keep the previous integral while saturated and pushing outward.
        integral = state.integral_n_s
        unsaturated_a -= params.ki_a_per_n_s * error_n * dt
    current_a = min(max(unsaturated_a, -limit), limit)
    return current_a, PidState(integral, error_n, True)
