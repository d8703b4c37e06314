"""Assist/resist force field: the intermediate loop of §2.4.1 of seed 004.

The workspace is divided into 17 regions 1/16 revolution (22.5°) apart; with 16 intervals the
nodes sit at −π, −7π/8, …, +π and cover a whole turn, so the ±135° workspace lies inside. The
stiffness k(θ) between nodes is interpolated linearly. Negative k is assistive (a spring pulling
the hand towards the target, plus a small damper against overshoot); positive k is resistive (a
spring repelling it from the target, an unstable field the patient must stabilise). With the
error e = θ − θ_target both cases are the one torque

    τ = k(θ)·e − c·ė,   c = damping_s·max(−k, 0),

and the force command to the impedance loop is τ / r (r = crank radius).

The resistive spring saturates (our choice; the paper is silent): for k > 0 the error is clipped
to ±`resist_saturation_rad` (0.25 rad, the width of the target), so the repelling torque is at
most k·0.25 rad. A linear repelling spring grows without bound with the error; where the arm's
own stiffness is low (near its kinematic singularity at θ ≈ −1 rad) the simulated patient could
never win back a large excursion, and the crank would be thrown against its stop.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "NODE_COUNT",
    "NODE_SPACING_RAD",
    "FieldParams",
    "field_torque_nm",
    "node_angle_rad",
    "stiffness_at",
]

#: Number of stiffness nodes (17 regions of §2.4.1 of seed 004).
NODE_COUNT = 17
#: Spacing of the nodes: 1/16 revolution.
NODE_SPACING_RAD = 2.0 * math.pi / 16.0


class FieldParams(BaseModel):
    """Parameters of the assist/resist field that are not the stiffness nodes themselves."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    crank_radius_m: float = Field(0.2, gt=0.0)
    # Damper of the assistive spring, as a time constant times |k| (the paper: "a small damper
    # added to reduce overshoot", value not given): 0.1 s gives c = 1 N·m·s/rad at k = −10.
    assist_damping_s: float = Field(0.1, ge=0.0)
    resist_saturation_rad: float = Field(0.25, gt=0.0)


def node_angle_rad(index: int) -> float:
    """Crank angle of node `index` (0 … 16): −π + index·π/8."""
    return -math.pi + index * NODE_SPACING_RAD


def stiffness_at(nodes: tuple[float, ...], angle_rad: float) -> float:
    """Stiffness in N·m/rad at a crank angle, interpolated linearly between the two nearest nodes.

    Angles beyond ±π are clamped to the end nodes (the crank's stops are at ±135°).
    """
    position = (angle_rad + math.pi) / NODE_SPACING_RAD
    if position <= 0.0:
        return nodes[0]
    if position >= NODE_COUNT - 1:
        return nodes[NODE_COUNT - 1]
    index = int(position)
    fraction = position - index
    return nodes[index] + fraction * (nodes[index + 1] - nodes[index])


def field_torque_nm(
    stiffness_nm_per_rad: float,
    error_rad: float,
    error_rate_rad_s: float,
    params: FieldParams,
) -> float:
    """Field torque on the crank for error e = θ − θ_target and its rate (see module docstring)."""
    if stiffness_nm_per_rad > 0.0:
        limit = params.resist_saturation_rad
        return stiffness_nm_per_rad * min(max(error_rad, -limit), limit)
    damping = params.assist_damping_s * -stiffness_nm_per_rad
    return stiffness_nm_per_rad * error_rad - damping * error_rate_rad_s
