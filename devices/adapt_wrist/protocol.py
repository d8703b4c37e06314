"""Per-station reproduction of the §IV scheduling math of seed 000 (eq. 14 and eq. 15), pure.

This is the ADAPT station's own copy for the seed-000 reproduction; it imports nothing but the
standard library so it can move to `scheduler/` unchanged.

* `allocate_trials` (eq. 14): trials per task ∝ PE_pre(tsk) · PE_post(tsk), the performance
  errors (failures out of the test trials) of the current pre-test and the previous post-test.
  Rounded to whole trials summing to the session size by the Sainte-Laguë divisor method (a
  divisor method never gives a task fewer trials when its error grows and the others' do not;
  largest remainders can). Ties go to the earlier task; all-zero errors split evenly.
* `update_difficulty` (eq. 15): D_t = D_{t-1} (1 + α (P_t − P_ref)), clamped to [d_min, d_max]
  (ours: the paper does not bound D; a positive floor keeps β's sign).
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["allocate_trials", "update_difficulty"]


def allocate_trials(
    pre_errors: Mapping[str, float], post_errors: Mapping[str, float], session_trials: int
) -> dict[str, int]:
    """Eq. 14 of seed 000: whole trials per task, summing to `session_trials`."""
    if session_trials < 0:
        raise ValueError(f"session_trials must be >= 0, got {session_trials}")
    if set(pre_errors) != set(post_errors):
        raise ValueError(f"tasks differ: {sorted(pre_errors)} vs {sorted(post_errors)}")
    tasks = list(pre_errors)
    weights = [float(pre_errors[t]) * float(post_errors[t]) for t in tasks]
    if any(w < 0 for w in weights):
        raise ValueError(f"performance errors must be >= 0, got {pre_errors}, {post_errors}")
    if sum(weights) == 0.0:
        weights = [1.0] * len(tasks)
    seats = [0] * len(tasks)
    for _ in range(session_trials):
        best = max(range(len(tasks)), key=lambda k: (weights[k] / (2 * seats[k] + 1), -k))
        seats[best] += 1
    return dict(zip(tasks, seats, strict=True))


def update_difficulty(
    difficulty: float,
    performance: float,
    reference: float,
    alpha: float,
    *,
    d_min: float = 0.1,
    d_max: float = 4.0,
) -> float:
    """Eq. 15 of seed 000 (α > 0 for doorknob and jar, α < 0 for the doorbell)."""
    updated = difficulty * (1.0 + alpha * (performance - reference))
    return min(max(updated, d_min), d_max)
