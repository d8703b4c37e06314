"""Clinic processes for integration tests: each a real `rehab-gym` subprocess on 127.0.0.1."""

from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from gym_core.config import ClinicConfig
from gym_core.history import HistoryStore
from protocols import PatientRecord

__all__ = ["ClinicProcesses", "ip", "network_namespaces", "wait_for"]

_EVERY: list[ClinicProcesses] = []


@atexit.register
def _stop_leftovers() -> None:
    for clinic in _EVERY:
        for proc in clinic.procs.values():
            if proc.poll() is None:
                proc.kill()


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str) -> object:
    """Poll `predicate` until it returns something truthy; fail the test after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class ClinicProcesses:
    """Starts, kills and stops named `rehab-gym` processes of one clinic file.

    Whatever a test leaves running is stopped when its worker exits (an hour-old orphan clinic
    from a failed fixture once slowed every later test on the machine).
    """

    def __init__(self, config: Path, log_dir: Path) -> None:
        self.config = config
        self.log_dir = log_dir
        log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        _EVERY.append(self)

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """Start `rehab-gym ARGS --config CONFIG` as process `name`."""
        log = (self.log_dir / f"{name}.log").open("ab")
        proc = subprocess.Popen(
            [sys.executable, "-m", "gym_core.cli", *args, "--config", str(self.config)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.procs[name] = proc
        return proc

    def start_core(self) -> None:
        """Start the clinic's router, history service and scheduler (stations are the test's)."""
        self.start("router", "router", "run")
        self.start("history", "history", "serve")
        self.start("scheduler", "scheduler", "run")

    def start_clinic(
        self, clinic: ClinicConfig, patients: Iterable[PatientRecord], stations: Iterable[str]
    ) -> None:
        """Put `patients` on file in the clinic's history, then start the router, history
        service, scheduler and each of `stations` (each process named by its station id)."""
        with HistoryStore(clinic.history_path) as store:
            for patient in patients:
                store.put_patient(patient)
        self.start_core()
        for station_id in stations:
            self.start(station_id, "station", "run", station_id)

    def kill(self, name: str) -> None:
        """SIGKILL a process, as a crash or a power cut would."""
        proc = self.procs.pop(name)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)

    def stop_all(self) -> dict[str, int | None]:
        """SIGTERM everything (newest first); return the exit codes."""
        for proc in reversed(list(self.procs.values())):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        codes = {}
        for name, proc in self.procs.items():
            try:
                codes[name] = proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[name] = None
        self.procs.clear()
        return codes

    def log(self, name: str) -> str:
        """What process `name` printed so far."""
        return (self.log_dir / f"{name}.log").read_text(errors="replace")


def ip(*args: str) -> None:
    """Run `ip ARGS` (iproute2), failing the test if it fails."""
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@contextmanager
def network_namespaces(stations: Sequence[str], *, subnet: str) -> Iterator[dict[str, str]]:
    """Namespaces (as root): "hub" at `SUBNET.1` on a bridge, and one per station at
    `SUBNET.10`, `.11`, ..., each joined to the bridge by a veth pair whose station end is
    named by the key `dev:<station>` (`ip -n NS link set DEV down` cuts that station off)."""
    tag = uuid.uuid4().hex[:6]
    names = {"hub": f"rg-hub-{tag}", **{sid: f"rg-{sid}-{tag}" for sid in stations}}
    try:
        for ns in names.values():
            ip("netns", "add", ns)
            ip("-n", ns, "link", "set", "lo", "up")
        hub = names["hub"]
        ip("-n", hub, "link", "add", "br0", "type", "bridge")
        ip("-n", hub, "addr", "add", f"{subnet}.1/24", "dev", "br0")
        ip("-n", hub, "link", "set", "br0", "up")
        devices = {}
        for k, sid in enumerate(stations):
            ns, here, there = names[sid], f"vh{k}{tag}", f"vs{k}{tag}"
            ip(
                "link",
                "add",
                here,
                "netns",
                hub,
                "type",
                "veth",
                "peer",
                "name",
                there,
                "netns",
                ns,
            )
            ip("-n", hub, "link", "set", here, "master", "br0")
            ip("-n", hub, "link", "set", here, "up")
            ip("-n", ns, "addr", "add", f"{subnet}.{10 + k}/24", "dev", there)
            ip("-n", ns, "link", "set", there, "up")
            devices[f"dev:{sid}"] = there
        yield {**names, **devices}
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def cli_in(ns: str, *args: str, log: Path) -> subprocess.Popen[bytes]:
    """`rehab-gym ARGS` in network namespace `ns`, its output appended to `log`."""
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, "-m", "gym_core.cli", *args],
        stdout=log.open("ab"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
