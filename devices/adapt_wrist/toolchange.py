"""The tool change of seed 000 §II-B as a checked sequence of steps in simulated time.

Return the mounted tool (if any) to its home slot: travel above the slot, descend, check the
dock sensor, unlock, check the plate is empty, rise. Fetch the task's tool: travel, descend,
check docked, lock, check the lock sensor and the tool-plate ID, rise, present. Any failed
check ends the change: a wrongly identified tool is unlocked back into its slot, the robot
rises clear of the rack, and the change reports its failure; it never presents a tool whose ID
is not the task's. Moves are minimum-jerk joint moves tracked by the joint PID.
"""

from __future__ import annotations

import numpy as np

from devices.adapt_wrist.motion import JointPidParams, MinJerkMove, PidState, pid_step
from devices.adapt_wrist.sim import RACK, TOOL_IDS, AdaptWristSim

__all__ = ["ToolChange", "planned_duration_s"]

_TRAVEL_S, _DOCK_S, _VALVE_S, _CLEAR_M = 1.2, 0.4, 0.3, 0.06
_SETTLE_S = 0.1


def _home(tool: str) -> int:
    return RACK.index(tool)


def planned_duration_s(mounted: str | None, target: str) -> float:
    """Simulated time of the change from `mounted` to `target` (0 if already mounted)."""
    if mounted == target:
        return 0.0
    one_way = _TRAVEL_S + 2 * (_DOCK_S + _SETTLE_S) + _VALVE_S
    return one_way * (2 if mounted is not None else 1) + _TRAVEL_S


class ToolChange:
    """Steps of one change; `tick(measurement)` returns the command until `done`."""

    def __init__(self, sim: AdaptWristSim, mounted: str | None, target: str) -> None:
        self._sim = sim
        self.target = target
        self.failure = ""
        self._steps: list[tuple] = []
        if mounted is not None:
            self._visit(_home(mounted), lock=False, expect_id=0)
        self._visit(_home(target), lock=True, expect_id=TOOL_IDS[target])
        self._steps.append(("move", sim.present_pose(), _TRAVEL_S))
        self._command = np.zeros(9)
        self._pid = JointPidParams(period_s=sim.control_period_s)
        self._pid_state = PidState(np.zeros(4))
        self._previous = np.array(sim.measure()[:4])
        self._velocity = np.zeros(4)
        self._index, self._elapsed, self._move = -1, 0.0, None
        self._pending_failure = ""
        self._hold = self._previous.copy()
        self._lock = float(sim.measure()[10])
        self._next()

    def _visit(self, slot: int, *, lock: bool, expect_id: int) -> None:
        sim = self._sim
        above, dock = sim.slot_pose(slot, lift_offset_m=_CLEAR_M), sim.slot_pose(slot)
        self._steps += [
            ("move", above, _TRAVEL_S),
            ("move", dock, _DOCK_S + _SETTLE_S),
            ("check_dock", slot + 1),
            ("valve", lock),
            ("check_tool", expect_id),
            ("move", above, _DOCK_S + _SETTLE_S),
        ]

    @property
    def done(self) -> bool:
        """True when every step passed or one failed."""
        return self._index >= len(self._steps) or bool(self.failure)

    def _next(self) -> None:
        self._index += 1
        self._elapsed = 0.0
        if self._index < len(self._steps) and self._steps[self._index][0] == "move":
            _, goal, duration = self._steps[self._index]
            self._move = (MinJerkMove(self._hold, goal, duration - _SETTLE_S), duration)

    def _fail(self, reason: str, measurement: np.ndarray) -> None:
        recovery = [("move", self._above(), _DOCK_S + _SETTLE_S)]
        if measurement[11] > 0 and round(measurement[11]) != TOOL_IDS[self.target]:
            # A wrong tool on the plate goes back into the slot it came from.
            recovery.insert(0, ("valve", False))
        self._steps[self._index + 1 :] = recovery
        self._pending_failure = reason
        self._next()

    def _above(self) -> np.ndarray:
        return self._hold + np.array([_CLEAR_M, 0.0, 0.0, 0.0])

    def tick(self, measurement: np.ndarray) -> np.ndarray:
        """One control period of the change: the 9-float device command."""
        period = self._sim.control_period_s
        q = np.array(measurement[:4])
        self._velocity += 0.17 * ((q - self._previous) / period - self._velocity)
        self._previous = q
        step = self._steps[self._index] if self._index < len(self._steps) else ("idle",)
        kind = step[0]
        if kind == "move":
            move, duration = self._move
            q_ref, v_ref = move.at(self._elapsed)
            if self._elapsed + 1e-9 >= duration:
                self._hold = move.end
                self._finish_step()
        else:
            q_ref, v_ref = self._hold, np.zeros(4)
            self._check(step, measurement)
        currents, self._pid_state = pid_step(
            self._pid_state, (q, self._velocity, q_ref, v_ref), self._pid
        )
        command = self._command
        command[:4] = currents
        command[4:8] = 0.0
        command[8] = self._lock
        self._elapsed += period
        return command

    def _finish_step(self) -> None:
        if self._index == len(self._steps) - 1 and self._pending_failure:
            self.failure = self._pending_failure
            return
        self._next()

    def _check(self, step: tuple, measurement: np.ndarray) -> None:
        kind = step[0]
        if kind == "check_dock":
            if round(measurement[12]) != step[1]:
                self._fail(
                    f"not docked at slot {step[1] - 1} (dock sensor {measurement[12]:.0f})",
                    measurement,
                )
                return
            self._finish_step()
        elif kind == "valve":
            self._lock = float(step[1])
            if self._elapsed + 1e-9 >= _VALVE_S:
                self._finish_step()
        elif kind == "check_tool":
            expected, read = step[1], round(measurement[11])
            locked = measurement[10] > 0.5
            if read != expected or locked != (expected > 0):
                self._fail(
                    f"tool plate reads id {read} (lock {locked}), expected {expected}", measurement
                )
                return
            self._finish_step()
