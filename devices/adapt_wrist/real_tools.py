"""Simulated "real" passive tools and the recording session that trains the task models.

Seed 000 §III-B records a subject turning real tools on a fixed F/T sensor with a motion sensor
on the tool. Here the tools are ground-truth 1-DOF stick-slip models (pure numpy, 1 kHz):

    I θ̈ = τ_hand − τ_spring(θ) − F(θ) sgn(θ̇) − b θ̇        while sliding,
    θ̇ = 0 while |θ̇| < v_stick and |τ_hand − τ_spring(θ)| < s·F(θ)   (static friction s ≥ 1),

with τ_spring = (k0 + k1|θ|) θ − preload and F(θ) = f0 + f1·max(σθ, 0), σ the direction of
turning (the doorknob turns towards negative angles, the jar closes towards positive ones).
Parameters are ours (the paper gives none): a doorknob whose stiffness and friction grow with
the turn (Fig. 6a: steeper and wider near −2 rad than near −0.5 rad), a jar that is almost pure
friction growing as it closes and stays put until the torque passes the threshold (Fig. 7a),
and a faucet with light friction and viscosity.

`record_session` lets a scripted subject turn and release the tool several times (a PD hand on
smooth random-speed cycles) and returns what the sensors saw, subsampled to 200 Hz.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["REAL_TOOLS", "RealToolParams", "Recording", "record_session", "tool_torque_nm"]


class RealToolParams(BaseModel):
    """A passive 1-DOF tool (see the module docstring for the model)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    inertia_kg_m2: float = Field(gt=0.0)
    stiffness_nm_per_rad: float = 0.0
    stiffening_nm_per_rad2: float = 0.0
    preload_nm: float = 0.0
    friction_nm: float = Field(ge=0.0)
    friction_slope_nm_per_rad: float = 0.0
    viscous_nm_s_per_rad: float = Field(0.0, ge=0.0)
    static_ratio: float = Field(1.3, ge=1.0)
    turn_sign: float = Field(1.0)
    angle_range_rad: tuple[float, float]
    stick_band_rad_s: float = Field(0.02, gt=0.0)


#: The tools of the rack (ground truth, never seen by the controllers).
REAL_TOOLS = {
    "doorknob": RealToolParams(
        inertia_kg_m2=0.002,
        stiffness_nm_per_rad=0.25,
        stiffening_nm_per_rad2=0.2,
        preload_nm=0.05,
        friction_nm=0.06,
        friction_slope_nm_per_rad=0.06,
        viscous_nm_s_per_rad=0.015,
        turn_sign=-1.0,
        angle_range_rad=(-2.2, 0.0),
    ),
    "jar": RealToolParams(
        inertia_kg_m2=0.004,
        friction_nm=0.3,
        friction_slope_nm_per_rad=2.0,
        viscous_nm_s_per_rad=0.0,
        static_ratio=1.3,
        turn_sign=1.0,
        angle_range_rad=(-0.8, 0.5),
    ),
    "faucet": RealToolParams(
        inertia_kg_m2=0.002,
        stiffness_nm_per_rad=0.05,
        friction_nm=0.12,
        viscous_nm_s_per_rad=0.05,
        turn_sign=1.0,
        angle_range_rad=(0.0, 1.6),
    ),
}


def _spring_nm(p: RealToolParams, angle: float) -> float:
    return (p.stiffness_nm_per_rad + p.stiffening_nm_per_rad2 * abs(angle)) * angle - (
        p.preload_nm * p.turn_sign
    )


def _friction_nm(p: RealToolParams, angle: float) -> float:
    return p.friction_nm + p.friction_slope_nm_per_rad * max(p.turn_sign * angle, 0.0)


def tool_torque_nm(p: RealToolParams, angle_rad: float, velocity_rad_s: float) -> float:
    """Torque the hand needs to keep the tool sliding at this state (no inertia)."""
    direction = math.copysign(1.0, velocity_rad_s)
    return (
        _spring_nm(p, angle_rad)
        + _friction_nm(p, angle_rad) * direction
        + p.viscous_nm_s_per_rad * velocity_rad_s
    )


def _step(p: RealToolParams, angle: float, velocity: float, hand_nm: float, dt: float):
    spring = _spring_nm(p, angle)
    if abs(velocity) < p.stick_band_rad_s:
        if abs(hand_nm - spring) < p.static_ratio * _friction_nm(p, angle):
            return angle, 0.0, 0.0
        direction = math.copysign(1.0, hand_nm - spring)
    else:
        direction = math.copysign(1.0, velocity)
    torque = spring + _friction_nm(p, angle) * direction + p.viscous_nm_s_per_rad * velocity
    acc = (hand_nm - torque) / p.inertia_kg_m2
    new_velocity = velocity + acc * dt
    if velocity != 0.0 and new_velocity * velocity < 0.0:
        new_velocity = 0.0
    new_angle = angle + new_velocity * dt
    low, high = p.angle_range_rad
    if not low <= new_angle <= high:
        new_angle, new_velocity = min(max(new_angle, low), high), 0.0
    return new_angle, new_velocity, (new_velocity - velocity) / dt


class Recording:
    """Sensor data of one session: angle, velocity, acceleration, hand torque (200 Hz rows)."""

    __slots__ = ("acceleration_rad_s2", "angle_rad", "cycle", "torque_nm", "velocity_rad_s")

    def __init__(self, rows: np.ndarray) -> None:
        self.angle_rad, self.velocity_rad_s = rows[:, 0], rows[:, 1]
        self.acceleration_rad_s2, self.torque_nm = rows[:, 2], rows[:, 3]
        self.cycle = rows[:, 4].astype(int)


def record_session(
    p: RealToolParams, *, cycles: int, rng: np.random.Generator, rate_hz: float = 200.0
) -> Recording:
    """A scripted subject turns the tool to near its far end and back `cycles` times.

    Sensor noise (our choice): torque 0.01 N·m, angle 0.5 mrad, velocity 0.02 rad/s,
    acceleration 2 rad/s² (standard deviations).
    """
    dt, every = 0.001, round(1000.0 / rate_hz)
    low, high = p.angle_range_rad
    rest = high if p.turn_sign < 0 else low
    if p.turn_sign > 0 and low < 0.0 < high:
        rest = 0.0
    far = low if p.turn_sign < 0 else high
    angle, velocity, rows = rest, 0.0, []
    for cycle in range(cycles):
        reach = rest + (far - rest) * rng.uniform(0.8, 0.97)
        back = 0.5 * low if low < 0.0 < high else rest  # the jar opens past its start
        for start, end in ((rest if cycle == 0 else angle, reach), (reach, back)):
            duration = rng.uniform(0.6, 2.0)
            n = round(duration / dt)
            for i in range(n + 300):
                s = min(i / n, 1.0)
                ref = start + (end - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
                hand = 6.0 * (ref - angle) - 0.15 * velocity + _spring_nm(p, ref)
                angle, velocity, acc = _step(p, angle, velocity, hand, dt)
                if i % every == 0:
                    rows.append((angle, velocity, acc, hand, cycle))
    data = np.array(rows, dtype=float)
    noise = rng.standard_normal((data.shape[0], 4)) * np.array([5e-4, 0.02, 2.0, 0.01])
    data[:, :4] += noise
    return Recording(data)
