"""E-stop latency, and what TLS with access control costs the bus. Not a test: run it and
read the table.

    python -m benchmarks.bench_security [--tries 200] [--out FILE.md]

E-stop: an enrolled clinic (`rehab-gym up`: router, history, scheduler, three Theradrive
stations on the realtime clock, each its own process), each station running a trial. A
coordinator engages the e-stop with one bus put; each station reports when it heard it (wall
clock) and how long after that its device was in the safe state (its monotonic clock). The
latency of one try is the slowest station's (heard - put) + safe_after_s. Then the
coordinator releases, restarts the trials, and tries again.

The floor: the same put, from this process through the plain clinic's router, to as many
bare zenoh-python processes as there are stations, each pacing a 1 kHz loop at a station's
scheduling, plus three idle ones (`benchmarks.fanout`); then the same with a key per paced
process (what a per-station e-stop key would give).

Cost of security: the same measurements on an enrolled clinic (TLS with mutual
authentication, the router's access control, its denial log) and on the same clinic
unenrolled (plain tcp on loopback), in the same run: a station's command round trip (a
real station answering an abort for no trial) and a telemetry-sized put (1 KiB) from a
station's identity to a dashboard's through the router.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

import zenoh

from benchmarks.clinic_bench import COORDINATOR, bench_clinic, command, stats_us
from benchmarks.fanout import fanout
from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.config import ClinicConfig, RealtimeConfig
from gym_core.realtime import enter_realtime_io
from protocols import (
    AbortTrial,
    ClinicKeys,
    SafetyEvent,
    StartTrial,
    StationStatus,
    decode,
    encode,
)

_COORDINATOR = COORDINATOR


@contextmanager
def _clinic(folder: Path, *, stations: int, enrolled: bool, clock: str) -> Iterator[ClinicConfig]:
    ids = [(f"td-{k + 1}", "theradrive") for k in range(stations)]
    with bench_clinic(folder, ids, enrolled=enrolled, clock=clock) as (clinic, _supervisor):
        yield clinic


def _wall(stamp: str) -> float:
    return datetime.fromisoformat(stamp).timestamp()


class _Watch:
    """The latest status of each station and the e-stop events, as they arrive."""

    def __init__(self, session: zenoh.Session, keys: ClinicKeys) -> None:
        self.cond = threading.Condition()
        self.states: dict[str, str] = {}
        self.events: list[SafetyEvent] = []
        self._handles = [
            session.declare_subscriber(keys.station("*", "status"), self._status),
            session.declare_subscriber(keys.station("*", "event"), self._event),
        ]

    def _status(self, sample: zenoh.Sample) -> None:
        status = decode(sample.payload.to_bytes(), StationStatus)
        with self.cond:
            self.states[status.station_id] = status.state
            self.cond.notify_all()

    def _event(self, sample: zenoh.Sample) -> None:
        event = decode(sample.payload.to_bytes(), SafetyEvent)
        with self.cond:
            self.events.append(event)
            self.cond.notify_all()

    def wait(self, predicate, timeout_s: float = 30.0) -> None:  # type: ignore[no-untyped-def]
        with self.cond:
            if not self.cond.wait_for(predicate, timeout=timeout_s):
                raise TimeoutError(f"stations: {self.states}")


def estop_latency(clinic: ClinicConfig, tries: int) -> dict[str, object]:
    """Put-to-safe-state latency of the slowest of the three stations, over `tries` engages."""
    keys = ClinicKeys(clinic.name)
    stations = [s.id for s in clinic.stations]
    slowest, every, hops, last_heard, ticks = [], [], [], [], []
    with open_session(clinic, _COORDINATOR) as session:
        client = ClinicClient(session, clinic.name)
        watch = _Watch(session, keys)
        for k in range(tries):
            for sid in stations:
                start = StartTrial(
                    session_id="bench", trial_id=f"bench-{k:04d}-{sid}", trial_index=k,
                    patient_id="bench", task="tracking", mode="position_adaptive",
                    duration_s=600.0, seed=k,
                )  # fmt: skip
                deadline = time.monotonic() + 10.0
                # Refused until the station has taken the last release in.
                while not (
                    reply := command(session, keys.station(sid, "cmd"), encode(start))
                ).accepted:
                    assert time.monotonic() < deadline, (k, sid, reply.reason, watch.states)
                    time.sleep(0.01)
            watch.wait(lambda: all(watch.states.get(s) == "running" for s in stations))
            time.sleep(0.05)
            engage = client.engage_estop(_COORDINATOR, reason="benchmark")
            put_at = _wall(engage.at)

            def answered(estop_id: str = engage.estop_id) -> list[SafetyEvent]:
                return [e for e in watch.events if e.estop_id == estop_id and e.heard_at]

            watch.wait(lambda: len(answered()) == len(stations))
            per_station, heard = [], []
            for event in answered():
                hop = _wall(event.heard_at) - put_at  # type: ignore[arg-type]
                hops.append(hop)
                heard.append(hop)
                ticks.append(event.safe_after_s or 0.0)
                per_station.append(hop + (event.safe_after_s or 0.0))
            every += per_station
            slowest.append(max(per_station))
            last_heard.append(max(heard))
            client.release_estop(_COORDINATOR)
    return {
        "to every station's safe state": stats_us(slowest),
        "to one station's safe state": stats_us(every),
        "bus hop (put to heard)": stats_us(hops),
        "bus hop to every station (put to the last to hear)": stats_us(last_heard),
        "heard to safe state (the loop's tick)": stats_us(ticks),
    }


def bus_costs(clinic: ClinicConfig, n: int) -> dict[str, dict[str, float]]:
    """Command round trip to a real station, and a 1 KiB put station -> dashboard."""
    keys = ClinicKeys(clinic.name)
    round_trips: list[float] = []
    with (
        open_session(clinic, _COORDINATOR) as coordinator,
        open_session(clinic, "dashboard.bench") as dashboard,
        open_session(clinic, "station.bench") as station,
    ):
        abort = encode(AbortTrial(trial_id="no-such-trial", reason="benchmark"))
        key = keys.station("td-1", "cmd")
        for _ in range(50):  # warm the routes
            command(coordinator, key, abort)
        for _ in range(n):
            t0 = time.perf_counter()
            reply = command(coordinator, key, abort)
            round_trips.append(time.perf_counter() - t0)
            assert reply.reason == "not running"
        topic = keys.station("bench", "telemetry")
        got = threading.Event()
        arrivals: list[float] = []

        def _arrive(sample: zenoh.Sample) -> None:
            sent = int.from_bytes(sample.payload.to_bytes()[:8], "little")
            arrivals.append(time.perf_counter_ns() - sent)
            got.set()

        sub = dashboard.declare_subscriber(keys.station("*", "telemetry"), _arrive)
        pub = station.declare_publisher(topic, express=True)
        time.sleep(0.5)
        body = bytes(1016)
        for _ in range(n):
            got.clear()
            pub.put(time.perf_counter_ns().to_bytes(8, "little") + body)
            got.wait(1.0)
            time.sleep(0.001)
        sub.undeclare()
        one_way = [ns / 1e9 for ns in arrivals]
    return {
        "command round trip": stats_us(round_trips),
        "telemetry put (1 KiB)": stats_us(one_way),
    }


def _table(title: str, rows: dict[str, dict[str, float]]) -> list[str]:
    lines = [
        f"### {title}",
        "",
        "| | n | p50 (us) | p99 (us) | max (us) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, s in rows.items():
        lines.append(
            f"| {name} | {s['n']:.0f} | {s['p50']:.0f} | {s['p99']:.0f} | {s['max']:.0f} |"
        )
    return [*lines, ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tries", type=int, default=200, help="e-stop engages (default 200)")
    parser.add_argument("--messages", type=int, default=2000, help="round trips and puts each")
    parser.add_argument("--stations", type=int, default=3, help="Theradrive stations (default 3)")
    parser.add_argument("--out", type=Path, help="also write the markdown here")
    args = parser.parse_args()
    # As `rehab-gym estop` does: the coordinator's put at real-time priority where allowed.
    enter_realtime_io(RealtimeConfig(), warn=False)
    root = Path(tempfile.mkdtemp(prefix="bench-security-"))
    lines = []
    try:
        with _clinic(
            root / "enrolled", stations=args.stations, enrolled=True, clock="realtime"
        ) as clinic:
            print(f"e-stop: {args.tries} engages, {args.stations} stations running trials ...")
            latency = estop_latency(clinic, args.tries)
            print("bus costs, enrolled ...")
            secured = bus_costs(clinic, args.messages)
        with _clinic(
            root / "plain", stations=args.stations, enrolled=False, clock="fast"
        ) as clinic:
            print("bus costs, plain tcp ...")
            plain = bus_costs(clinic, args.messages)
            print("the e-stop's floor: bare zenoh-python fan-out through the same router ...")
            connect = clinic.bus.connect[0]
            floor = fanout(connect, paced=args.stations, idle=3, tries=args.tries)
            own = fanout(connect, paced=args.stations, idle=3, tries=args.tries, own_keys=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    title = f"E-stop: a bus put to the safe state, {args.stations} realtime stations in trials"
    lines += _table(title, latency)  # type: ignore[arg-type]
    floor_title = (
        f"The floor: the same put to {args.stations} bare zenoh-python processes pacing a 1 kHz"
        " loop (and 3 idle ones), plain router"
    )
    lines += _table(floor_title, floor)
    lines += _table("The same, each paced process on a key of its own, put to in turn", own)
    every = latency["bus hop to every station (put to the last to hear)"]
    bare = floor["to every paced subscriber"]
    lines += [
        "| e-stop's hop to every station / bare fan-out to every paced one | p50 | p99 |",
        "| --- | --- | --- |",
        f"| ratio | {every['p50'] / bare['p50']:.2f}x | {every['p99'] / bare['p99']:.2f}x |",  # type: ignore[index]
        "",
    ]
    lines += _table("Bus, enrolled (TLS, mutual authentication, access control)", secured)
    lines += _table("Bus, plain tcp on loopback (not enrolled)", plain)
    lines += ["| ratio enrolled / plain | p50 | p99 |", "| --- | --- | --- |"]
    for name in secured:
        p50 = secured[name]["p50"] / plain[name]["p50"]
        p99 = secured[name]["p99"] / plain[name]["p99"]
        lines.append(f"| {name} | {p50:.2f}x | {p99:.2f}x |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
