"""The tool change of seed 000 §II-B as a checked sequence of steps in simulated time.

Return the mounted tool (if any) to its home slot: travel above the slot, descend, check the
dock sensor, unlock, check the plate is empty, rise. Fetch the task's tool: travel, descend,
check docked, lock, check the lock sensor and the tool-plate ID, rise, present. A valve step
waits for the lock sensor to read the commanded state, at most twice the valve's travel time
(`valve_time_s` of the sim's parameters), and ends once the sensor has agreed for 50 ms in a
row (a debounce, and time for the plates to seat before the tool-plate ID is read and the
joints take the tool's weight). Any failed check ends the change: the valve is set to what the
lock sensor reads (so nothing latches or lets go later), a wrongly identified tool just locked
is unlocked back into its slot only while the dock sensor shows that slot (anywhere else the
lock stays closed, since opening it away from the rack drops the tool), the robot rises clear
of the rack, and the change reports its failure; it never presents a tool whose ID is not the
task's. Moves are minimum-jerk joint moves tracked by the joint PID.
"""

from __future__ import annotations

import numpy as np

from devices.adapt_wrist.motion import JointPidParams, MinJerkMove, PidState, pid_step
from devices.adapt_wrist.sim import RACK, TOOL_IDS, AdaptWristSim

__all__ = ["ToolChange", "planned_duration_s"]

_TRAVEL_S, _DOCK_S, _CLEAR_M = 1.2, 0.4, 0.06
_SETTLE_S, _SEAT_S = 0.1, 0.05


def _home(tool: str) -> int:
    return RACK.index(tool)


def _valve_timeout_s(valve_time_s: float) -> float:
    """Longest wait for the lock sensor after a valve command: twice the valve's travel."""
    return 2.0 * valve_time_s


def planned_duration_s(mounted: str | None, target: str, *, valve_time_s: float) -> float:
    """Longest simulated time of a successful change from `mounted` to `target` (0 if mounted).

    Each valve step is counted at its timeout, so a slow valve still fits.
    """
    if mounted == target:
        return 0.0
    one_way = _TRAVEL_S + 2 * (_DOCK_S + _SETTLE_S) + _valve_timeout_s(valve_time_s) + _SEAT_S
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
        self._valve_timeout_s = _valve_timeout_s(sim.params.valve_time_s)
        self._command = np.zeros(9)
        self._pid = JointPidParams(period_s=sim.control_period_s)
        self._pid_state = PidState(np.zeros(4))
        self._previous = np.array(sim.measure()[:4])
        self._velocity = np.zeros(4)
        self._index, self._elapsed, self._move = -1, 0.0, None
        self._seat_periods = round(_SEAT_S / sim.control_period_s)
        self._agreeing = 0  # periods in a row the lock sensor has read the valve's command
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
            ("check_tool", expect_id, slot + 1),
            ("move", above, _DOCK_S + _SETTLE_S),
        ]

    @property
    def done(self) -> bool:
        """True when every step passed or one failed."""
        return self._index >= len(self._steps) or bool(self.failure)

    def _next(self) -> None:
        self._index += 1
        self._elapsed, self._agreeing = 0.0, 0
        if self._index < len(self._steps) and self._steps[self._index][0] == "move":
            _, goal, duration = self._steps[self._index]
            self._move = (MinJerkMove(self._hold, goal, duration - _SETTLE_S), duration)

    def _fail(self, reason: str, measurement: np.ndarray) -> None:
        locked = measurement[10] > 0.5
        self._lock = float(locked)
        recovery = [("move", self._above(), _DOCK_S + _SETTLE_S)]
        step = self._steps[self._index]
        if (
            not self._pending_failure
            and step[0] == "check_tool"
            and step[1] > 0
            and locked
            and round(measurement[12]) == step[2]
        ):
            # The wrong tool was just locked in this slot, which the dock sensor still shows:
            # it goes back where it came from.
            recovery.insert(0, ("valve", False))
        self._steps[self._index + 1 :] = recovery
        self._pending_failure = (
            f"{self._pending_failure}; then {reason}" if self._pending_failure else reason
        )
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
            if (measurement[10] > 0.5) == step[1]:
                self._agreeing += 1
                if self._agreeing >= self._seat_periods:
                    self._finish_step()
                return
            self._agreeing = 0
            if self._elapsed + 1e-9 >= self._valve_timeout_s:
                state = "open" if step[1] else "closed"
                self._fail(
                    f"lock sensor still {state} {self._elapsed:.2f} s after the valve command",
                    measurement,
                )
        elif kind == "check_tool":
            expected, read = step[1], round(measurement[11])
            locked = measurement[10] > 0.5
            if read != expected or locked != (expected > 0):
                self._fail(
                    f"tool plate reads id {read} (lock {locked}), expected {expected}", measurement
                )
                return
            self._finish_step()
