"""The exercise protocols of seed 002 as tasks, and their minimum-jerk target trajectories.

Tasks (section II-D, II-E of seed 002), all in the shoulder frame of Fig. 3 (m):

* ``spatial_tracking``: from a home position H = (-0.10, 0.30, -0.20) to seven targets and back,
  in the fixed order of the paper: bottom-left, bottom-right, second-lowest left, ..., the
  seventh directly above home. The targets span 55 cm in x (H_x +- 0.275) and 13 cm in z
  (four evenly spaced heights from H_z - 0.065 to H_z + 0.065); three repetitions.
* ``side_to_side``: two targets 30 cm apart at chest level (x = -0.25 and 0.05, z = -0.20),
  20 one-way movements, the patient active throughout ("always active").
* ``side_to_side_relaxed``: the same, with the patient relaxed for the first five movements
  ("relaxed to active").

The target cursor moves along minimum-jerk paths with peak speed `peak_speed_m_s` (0.12 m/s in
the paper; T = 1.875 D / v_peak for a movement of length D) and rests `dwell_s` at each end
(unstated; 0.5 s). The forward coordinate y is not part of the paper's task (subjects chose a
comfortable y); here the cursor keeps y = 0.30 m, the comfortable reach we assume, so the
controller and the patient hold it there. A movement's index within one repetition is the
segment that selects the multiple-a model (seed 001).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HOME_M", "TASKS", "Trajectory", "build_trajectory", "waypoints"]

#: Task names offered to the scheduler.
TASKS = ("spatial_tracking", "side_to_side", "side_to_side_relaxed")

#: Home position of the spatial-tracking protocol (shoulder frame, m).
HOME_M = (-0.10, 0.30, -0.20)

_SIDE_LEFT_M = (-0.25, 0.30, -0.20)
_SIDE_RIGHT_M = (0.05, 0.30, -0.20)
_SIDE_MOVEMENTS = 20
_RELAXED_MOVEMENTS = 5
_SPATIAL_REPETITIONS = 3


@dataclass(frozen=True)
class Trajectory:
    """A desired trajectory sampled at the control period, plus its bookkeeping.

    Arrays have one row per control tick: `pos_m`, `vel_m_s` (N x 3), `segment` (N, the index of
    the movement within its repetition), `cycle_time_s` (N, time within the repetition).
    """

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    segment: np.ndarray
    cycle_time_s: np.ndarray
    period_s: float
    cycle_s: float
    segments_per_cycle: int
    movement_end_s: np.ndarray
    relaxed_until_s: float
    targets_m: np.ndarray
    lead_in_s: float  # the rest at the start, before the first movement

    @property
    def ticks(self) -> int:
        """Number of control ticks."""
        return len(self.segment)


def waypoints(task: str) -> tuple[np.ndarray, int, int]:
    """(points, movements per repetition, repetitions) of a task; points[0] is the start."""
    if task == "spatial_tracking":
        hx, hy, hz = HOME_M
        heights = hz + np.linspace(-0.065, 0.065, 4)
        targets = []
        for level in range(3):
            targets += [(hx - 0.275, hy, heights[level]), (hx + 0.275, hy, heights[level])]
        targets.append((hx, hy, heights[3]))
        points = [HOME_M]
        for target in targets:
            points += [target, HOME_M]
        return np.array(points), 2 * len(targets), _SPATIAL_REPETITIONS
    if task in ("side_to_side", "side_to_side_relaxed"):
        return np.array([_SIDE_LEFT_M, _SIDE_RIGHT_M, _SIDE_LEFT_M]), 2, _SIDE_MOVEMENTS // 2
    raise ValueError(f"task {task!r} unknown; tasks: {TASKS}")


def build_trajectory(
    task: str,
    *,
    peak_speed_m_s: float = 0.12,
    dwell_s: float = 0.5,
    lead_in_s: float = 2.0,
    period_s: float = 0.001,
) -> Trajectory:
    """Sample the task's minimum-jerk cursor path at `period_s`.

    The cursor first rests `lead_in_s` at the start (segment 0, cycle time 0) while the arm is
    handed over to the orthosis; the repetitions follow.
    """
    points, per_cycle, repetitions = waypoints(task)
    if peak_speed_m_s <= 0.0:
        raise ValueError(f"peak_speed_m_s must be > 0, got {peak_speed_m_s}")
    pos, vel, seg = [], [], []
    for index in range(per_cycle):
        a, b = points[index], points[index + 1]
        p, v = _min_jerk(a, b, peak_speed_m_s, dwell_s, period_s)
        pos.append(p)
        vel.append(v)
        seg.append(np.full(len(p), index))
    cycle_pos, cycle_vel, cycle_seg = (np.concatenate(x) for x in (pos, vel, seg))
    n_cycle = len(cycle_seg)
    lengths = np.array([len(s) for s in seg])
    ends = (np.cumsum(np.tile(lengths, repetitions))) * period_s
    lead = round(lead_in_s / period_s)
    ends = ends + lead * period_s
    relaxed = ends[_RELAXED_MOVEMENTS - 1] if task == "side_to_side_relaxed" else 0.0
    return Trajectory(
        pos_m=np.concatenate([np.tile(points[0], (lead, 1)), np.tile(cycle_pos, (repetitions, 1))]),
        vel_m_s=np.concatenate([np.zeros((lead, 3)), np.tile(cycle_vel, (repetitions, 1))]),
        segment=np.concatenate([np.zeros(lead, int), np.tile(cycle_seg, repetitions)]),
        cycle_time_s=np.concatenate(
            [np.zeros(lead), np.tile(np.arange(n_cycle) * period_s, repetitions)]
        ),
        period_s=period_s,
        cycle_s=n_cycle * period_s,
        segments_per_cycle=per_cycle,
        movement_end_s=ends,
        relaxed_until_s=float(relaxed),
        targets_m=points[1 : per_cycle + 1],
        lead_in_s=lead * period_s,
    )


def _min_jerk(
    start: np.ndarray, end: np.ndarray, peak_speed: float, dwell_s: float, period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    distance = float(np.linalg.norm(end - start))
    move_s = max(1.875 * distance / peak_speed, period_s)
    t = np.arange(round((move_s + dwell_s) / period_s)) * period_s
    tau = np.clip(t / move_s, 0.0, 1.0)
    shape = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    rate = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / move_s
    delta = end - start
    return start + shape[:, None] * delta, rate[:, None] * delta
