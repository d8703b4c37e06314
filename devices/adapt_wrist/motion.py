"""Joint-space motion for tool changes and identification: minimum-jerk moves and a PID.

Pure numpy; the PID is `pid_step(state, measurement, params) -> (currents, state)`. Gains are
ours (the paper's AMTEC modules run their own position loops): about 30 rad/s bandwidth on
the lift, yaw and pitch with the simulated drives' inertia, 40 rad/s on the roll.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["JointPidParams", "MinJerkMove", "PidState", "pid_step"]


class JointPidParams(BaseModel):
    """PID gains per joint (lift, yaw, pitch, roll), in A per unit of error."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    period_s: float = Field(0.001, gt=0.0)
    kp: tuple[float, float, float, float] = (105.0, 56.0, 56.0, 24.0)
    kd: tuple[float, float, float, float] = (7.0, 3.7, 3.7, 1.2)
    ki: tuple[float, float, float, float] = (300.0, 150.0, 150.0, 30.0)
    current_cap_a: tuple[float, float, float, float] = (6.0, 6.0, 6.0, 5.0)


class PidState(NamedTuple):
    """Integral of the position error per joint."""

    integral: np.ndarray


def pid_step(
    state: PidState,
    measurement: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    params: JointPidParams,
) -> tuple[np.ndarray, PidState]:
    """Currents for (q, qdot, q_ref, qdot_ref); the integral stops growing when capped."""
    q, qdot, q_ref, qdot_ref = measurement
    kp, kd, ki, cap = _gains(params)
    error = q_ref - q
    integral = state.integral + error * params.period_s
    current = kp * error + kd * (qdot_ref - qdot) + ki * integral
    saturated = np.abs(current) > cap
    if saturated.any():
        integral = np.where(saturated, state.integral, integral)
        current = np.minimum(np.maximum(current, -cap), cap)
    return current, PidState(integral)


@lru_cache(maxsize=8)
def _gains(params: JointPidParams) -> tuple[np.ndarray, ...]:
    """The gains as arrays, built once per (frozen, hashable) parameter set."""
    return tuple(
        np.asarray(g, dtype=float) for g in (params.kp, params.kd, params.ki, params.current_cap_a)
    )


class MinJerkMove:
    """q(t) from `start` to `end` in `duration_s` along the minimum-jerk profile."""

    __slots__ = ("duration_s", "end", "start")

    def __init__(self, start: np.ndarray, end: np.ndarray, duration_s: float) -> None:
        if duration_s <= 0.0:
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        self.start = np.array(start, dtype=float)
        self.end = np.array(end, dtype=float)
        self.duration_s = duration_s

    def at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at `time_s` after the start (held at the end)."""
        s = min(max(time_s / self.duration_s, 0.0), 1.0)
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5
        rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.duration_s
        delta = self.end - self.start
        return self.start + delta * shape, delta * rate
