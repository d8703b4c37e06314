"""The e-stop's floor: one put to several bare zenoh-python subscriber processes through a
router, each process pacing a 1 kHz loop as a station does.

`bench_security` runs it against the plain clinic's router in the same run as the e-stop, so
the e-stop's latency is read beside what Zenoh itself takes on this machine to reach as many
processes: the same put options (real-time priority, blocking congestion control, express),
the subscribers at a station's scheduling (its realtime section's defaults: the loop at
SCHED_FIFO, Zenoh's threads one below) and as many idle subscribers as the clinic has other
e-stop listeners (history, scheduler, dashboard).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

import zenoh

from gym_core.clocks import RT_SPIN_WINDOW_S, RealtimeClock
from gym_core.config import RealtimeConfig
from gym_core.realtime import enter_realtime, enter_realtime_io

from .clinic_bench import stats_us

__all__ = ["fanout"]

_KEY = "bench/raw/fanout"


def _session(connect: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(conf)


def _subscriber(connect: str, key: str, *, paced: bool) -> None:
    """Record when each put arrives (wall clock) until stdin closes; print them as JSON."""
    config = RealtimeConfig()
    if paced:
        enter_realtime_io(config, warn=False)
    heard: dict[str, float] = {}
    with _session(connect) as session:

        def arrive(sample: zenoh.Sample) -> None:
            heard.setdefault(sample.payload.to_string(), time.time())

        _handle = session.declare_subscriber(key, arrive)  # kept: a dropped one undeclares
        print("ready", flush=True)
        done = threading.Event()
        threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
        if paced:
            enter_realtime(config)
            clock = RealtimeClock(0.001, RT_SPIN_WINDOW_S)
            clock.start()
            while not done.is_set():
                clock.wait_for_tick()
        done.wait()
    print(json.dumps(heard), flush=True)


def fanout(
    connect: str, *, paced: int, idle: int, tries: int, own_keys: bool = False
) -> dict[str, dict[str, float]]:
    """Put `tries` messages, 20 ms apart, to `paced` + `idle` subscriber processes; the
    latency to the slowest paced one and to each, in us. With `own_keys`, each paced process
    subscribes to a key of its own, and each message is put to those keys in turn, then to
    the idle ones' shared key."""
    keys = [f"{_KEY}/{k}" if own_keys else _KEY for k in range(paced)]

    def start(k: int) -> subprocess.Popen[str]:
        pace = ["--paced"] if k < paced else []
        return subprocess.Popen(
            [sys.executable, "-m", "benchmarks.fanout", connect, *pace,
             "--key", keys[k] if k < paced else _KEY],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip

    procs = [start(k) for k in range(paced + idle)]
    sent: dict[str, float] = {}
    try:
        for proc in procs:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        with _session(connect) as session:
            options = {
                "priority": zenoh.Priority.REAL_TIME,
                "congestion_control": zenoh.CongestionControl.BLOCK,
                "express": True,
            }
            time.sleep(1.0)  # the subscribers' routes declared at the router
            for k in range(-20, tries):  # 20 to warm the routes, not counted
                name = str(k)
                if k >= 0:
                    sent[name] = time.time()
                for key in dict.fromkeys([*keys, _KEY]):
                    session.put(key, name, **options)
                time.sleep(0.02)
            time.sleep(0.2)
        heard = [json.loads(proc.communicate("", timeout=30)[0]) for proc in procs[:paced]]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
    slowest, each = [], []
    for name, at in sent.items():
        hops = [h[name] - at for h in heard if name in h]
        if len(hops) == paced:
            slowest.append(max(hops))
            each += hops
    return {"to every paced subscriber": stats_us(slowest), "to one": stats_us(each)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="One subscriber of the fan-out baseline.")
    parser.add_argument("connect", metavar="ENDPOINT")
    parser.add_argument("--paced", action="store_true", help="pace a 1 kHz loop meanwhile")
    parser.add_argument("--key", default=_KEY)
    _args = parser.parse_args()
    _subscriber(_args.connect, _args.key, paced=_args.paced)
