"""Station benchmarks: cost per 1 kHz tick, real-time factor in fast mode, realtime pacing.

Not a test: run it on a quiet machine and read the table.

    python benchmarks/bench_stations.py [--realtime-s 60] [--fast-s 120] [--out FILE.md]

1. Tick cost: the driver's trial program alone (device physics + controllers), timed over
   batches of 1000 ticks.
2. Fast mode: a whole station (`StationRuntime` with a real in-process Zenoh session,
   telemetry frames published, outbox, raw record) running one trial; real-time factor =
   simulated seconds / wall seconds.
3. Realtime mode: the same station paced to the wall clock; lateness of every tick's wake-up
   (p50, p99, max) over the trial.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from devices.registry import make_driver
from gym_core.config import ClinicConfig, StationConfig
from gym_core.runtime import StationRuntime
from protocols import ClinicKeys, StartTrial, TrialResult, decode, encode

#: (device kind, task, mode, patient) of each benchmarked station.
STATIONS = [
    ("theradrive", "tracking", "position_adaptive", {"impairment_a": 0.3, "impairment_b": 2.0}),
    ("pneu_wrex", "side_to_side", "aan_forgetting", {"fugl_meyer": 35.0}),
    ("adapt_wrist", "doorknob", "practice", {}),
]


def tick_cost_us(kind: str, task: str, mode: str, patient: dict, ticks: int = 20_000) -> dict:
    """Mean and spread of the program's cost per tick, in microseconds.

    Timed in batches of 1000 ticks; a trial that ends (ADAPT trials end with their task) is
    replaced by the next one outside the timing.
    """
    driver = make_driver(kind)

    def new_program():  # type: ignore[no-untyped-def]
        return driver.start_trial(
            task=task,
            mode=mode,
            difficulty=1.0,
            duration_s=ticks * driver.device.control_period_s + 1.0,
            seed=0,
            patient=patient,
            learned_state=None,
        )

    program = new_program()
    per_batch = []
    for _ in range(ticks // 1000):
        elapsed, done = 0.0, 0
        while done < 1000:
            if program.done:
                program = new_program()
            start = time.perf_counter()
            while done < 1000 and not program.done:
                program.tick()
                done += 1
            elapsed += time.perf_counter() - start
        per_batch.append(elapsed / 1000 * 1e6)
    values = np.array(per_batch)
    return {
        "mean": float(values.mean()),
        "p50": float(np.median(values)),
        "max": float(values.max()),
    }


def _local_session() -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", "[]")
    return zenoh.open(conf)


def station_trial(
    kind: str, task: str, mode: str, patient: dict, *, clock: str, duration_s: float
) -> dict:
    """Run one trial on a whole station; return the loop metrics it reported."""
    with tempfile.TemporaryDirectory() as tmp, _local_session() as session:
        station = StationConfig(id="bench", device=kind, clock=clock)
        clinic = ClinicConfig(name="bench", data_dir=Path(tmp), stations=(station,))
        keys = ClinicKeys(clinic.name)
        runtime = StationRuntime(clinic, station, make_driver(kind, fast=clock == "fast"), session)
        results: list[TrialResult] = []
        sub = session.declare_subscriber(
            keys.station("bench", "trial"),
            lambda s: results.append(decode(s.payload.to_bytes(), TrialResult)),
        )
        loop = threading.Thread(target=runtime.run)
        loop.start()
        command = StartTrial(
            session_id="bench",
            trial_id=f"bench-{clock}",
            trial_index=0,
            patient_id="bench",
            task=task,
            mode=mode,
            duration_s=duration_s,
            seed=0,
            patient=patient,
        )
        list(session.get(keys.station("bench", "cmd"), payload=encode(command), timeout=5))
        while not results:
            time.sleep(0.05)
        runtime.stop()
        loop.join()
        sub.undeclare()
        return results[0].metrics


def rfwr_prediction_us(calls: int = 20_000) -> dict[str, float]:
    """Cost of one learned task-model torque (RFWR blend + Karnopp features), per ADAPT task."""
    from devices.adapt_wrist.identification import load_models

    costs = {}
    for task, model in load_models().tasks.items():
        angles = np.linspace(-1.5, 0.2, calls)
        start = time.perf_counter()
        for angle in angles:
            model.torque_nm(float(angle), 0.3)
        costs[task] = (time.perf_counter() - start) / calls * 1e6
    return costs


def wrex_controller_us(ticks: int = 20_000) -> dict[str, float]:
    """Cost of one Pneu-WREX controller tick (eq. 1 and 15 of seed 002), per variant of seed
    001, on the spatial-tracking trajectory; the controller alone, no physics."""
    from devices.pneu_wrex.control import initial_state, step
    from devices.pneu_wrex.protocols import build_trajectory
    from devices.pneu_wrex.station import controller_params

    trajectory = build_trajectory("spatial_tracking")
    costs = {}
    for mode in ("single_a", "multiple_a", "time_based"):
        params = controller_params(mode, trajectory)
        state = initial_state(params)
        measured = np.zeros(14)  # the layout `step` reads: x, x', x_d, x_d', cycle time, segment
        n = min(ticks, trajectory.ticks)
        start = time.perf_counter()
        for i in range(n):
            measured[:3] = measured[6:9] = trajectory.pos_m[i]
            measured[12], measured[13] = trajectory.cycle_time_s[i], trajectory.segment[i]
            _, state = step(state, measured, params)
        costs[mode] = (time.perf_counter() - start) / n * 1e6
    return costs


def _sim_s(metrics: dict) -> float:
    """Device time a trial ran (an ADAPT trial ends with its task, before `duration_s`)."""
    return metrics["loop_ticks"] * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realtime-s", type=float, default=60.0)
    parser.add_argument("--fast-s", type=float, default=120.0)
    parser.add_argument("--out", type=Path, default=None, help="Also write the table here.")
    args = parser.parse_args()
    lines = [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "",
        "| station | tick cost mean (us) | tick cost p50 / max of 1000-tick batches (us) "
        "| fast-mode real-time factor | realtime lateness p50 / p99 / max (us) | overruns |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for kind, task, mode, patient in STATIONS:
        cost = tick_cost_us(kind, task, mode, patient)
        fast = station_trial(kind, task, mode, patient, clock="fast", duration_s=args.fast_s)
        real = station_trial(
            kind, task, mode, patient, clock="realtime", duration_s=args.realtime_s
        )
        lines.append(
            f"| {kind} ({mode}) | {cost['mean']:.1f} | {cost['p50']:.1f} / {cost['max']:.1f} "
            f"| {fast['loop_realtime_factor']:.1f}x over {_sim_s(fast):.0f} s "
            f"| {real['loop_lateness_p50_us']:.0f} / {real['loop_lateness_p99_us']:.0f} / "
            f"{real['loop_lateness_max_us']:.0f} over {_sim_s(real):.0f} s "
            f"| {real['loop_overruns']:.0f} |"
        )
    wrex = wrex_controller_us()
    rfwr = rfwr_prediction_us()
    lines += [
        "",
        "Pneu-WREX controller alone, one tick, in us: "
        + ", ".join(f"{mode} {cost:.1f}" for mode, cost in wrex.items()),
        "",
        "ADAPT task models, one torque prediction (RFWR over Karnopp local models), in us: "
        + ", ".join(f"{task} {cost:.1f}" for task, cost in rfwr.items()),
    ]
    table = "\n".join(lines)
    print(table)
    if args.out:
        args.out.write_text(table + "\n")


if __name__ == "__main__":
    main()
