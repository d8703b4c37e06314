"""Benchmark: controller cost per tick (each variant) and the station's real-time factor.

Run with ``python -m devices.pneu_wrex.benchmark``; prints one JSON object.
"""

from __future__ import annotations

import json
import time

import numpy as np

from devices.pneu_wrex.control import initial_state, step
from devices.pneu_wrex.protocols import build_trajectory
from devices.pneu_wrex.station import PneuWrexDriver, controller_params

__all__ = ["benchmark"]


def _controller_us(mode: str, ticks: int) -> float:
    traj = build_trajectory("spatial_tracking")
    params = controller_params(mode, traj)
    state = initial_state(params)
    m = np.zeros(14)
    start = time.perf_counter()
    for i in range(ticks):
        m[:3] = traj.pos_m[i]
        m[6:9] = traj.pos_m[i]
        m[12] = traj.cycle_time_s[i]
        m[13] = traj.segment[i]
        _, state = step(state, m, params)
    return (time.perf_counter() - start) / ticks * 1e6


def benchmark(ticks: int = 20000) -> dict:
    """Microseconds per controller tick for each variant; real-time factor of a fast-mode trial."""
    result = {
        f"controller_us_per_tick_{mode}": _controller_us(mode, ticks)
        for mode in ("single_a", "multiple_a", "time_based")
    }
    driver = PneuWrexDriver()
    program = driver.start_trial(
        task="side_to_side", mode="aan_forgetting", difficulty=0.5, duration_s=ticks / 1000,
        seed=0, patient={"fugl_meyer": 30}, learned_state=None,
    )  # fmt: skip
    start = time.perf_counter()
    while not program.done:
        program.tick()
    elapsed = time.perf_counter() - start
    result["station_us_per_tick"] = elapsed / ticks * 1e6
    result["station_real_time_factor"] = ticks * driver.device.control_period_s / elapsed
    return result


if __name__ == "__main__":
    print(json.dumps(benchmark(), indent=2))
