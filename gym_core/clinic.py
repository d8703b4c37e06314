"""Running a clinic from the coordinator's seat: start it, register patients, run sessions.

These are the typed functions behind `rehab-gym up`, `rehab-gym demo` and
`rehab-gym session run`; the CLI only parses arguments and prints.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from protocols import (
    ClinicSessionPlan,
    PatientHistory,
    PatientSchedule,
    SessionEvent,
    SessionPlan,
    TrialResult,
)

from .bus import (
    clinic_security,
    coordinator_identity,
    open_session,
    router_identity,
    zenoh_config,
)
from .client import ClinicClient
from .config import ClinicConfig, load_config
from .errors import ConfigError, GymError, RefusedError, TransportError
from .supervisor import Supervisor, clinic_processes

__all__ = [
    "RouterRules",
    "SessionOutcome",
    "free_port",
    "run_session",
    "running_clinic",
    "session_patients",
    "viewer_url",
    "write_clinic_file",
]

_STARTUP_S = 120.0


def viewer_url(*, grpc_port: int, web_port: int) -> str:
    """Address of rerun's web viewer on 127.0.0.1, connected to its gRPC server there."""
    proxy = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
    return f"http://127.0.0.1:{web_port}/?url={proxy}"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _bind_error(endpoint: str) -> str | None:
    """Why a router could not listen on a `tcp/HOST:PORT` endpoint now, or None if it could."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    if protocol != "tcp" or not port.isdigit():
        return None  # other links: left to Zenoh
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        # As a listener does: a port still in TIME_WAIT from a clinic just stopped is free.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, int(port)))
        except OSError as err:
            return err.strerror or str(err)
    return None


def write_clinic_file(
    folder: Path,
    *,
    name: str,
    stations: list[tuple[str, str]],
    port: int | None = None,
    fast_speed_limit: float | None = None,
) -> Path:
    """Write a loopback-only clinic file for `stations` [(id, device kind)] into `folder`,
    each on the `fast` clock (paced to `fast_speed_limit` if given)."""
    folder.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{port or free_port()}"
    lines = [
        f'name = "{name}"',
        'data_dir = "data"',
        "",
        "[bus]",
        f'router_listen = ["{endpoint}"]',
        f'connect = ["{endpoint}"]',
        "",
    ]
    for station_id, device in stations:
        lines += [
            "[[stations]]",
            f'id = "{station_id}"',
            f'device = "{device}"',
            'clock = "fast"',
            *([f"fast_speed_limit = {fast_speed_limit}"] if fast_speed_limit else []),
            "",
        ]
    path = folder / "clinic.toml"
    path.write_text("\n".join(lines))
    return path


@contextmanager
def running_clinic(
    config_path: Path,
    *,
    on_note: Callable[[str], None] = lambda _note: None,
    on_restart: Callable[[str], None] | None = None,
    dashboard_args: list[str] | None = None,
    stop: threading.Event | None = None,
) -> Iterator[tuple[ClinicConfig, ClinicClient, Supervisor]]:
    """Start every process of the clinic file, wait until all are up, stop them on exit.

    While it waits, a process that crashes is restarted (`on_restart` gets the supervisor's
    line; `on_note` if None), and `stop` being set ends the wait with `TransportError`.
    `dashboard_args` (the arguments of `rehab-gym dashboard`) adds a dashboard process.
    """
    stop = stop or threading.Event()
    on_restart = on_restart or on_note
    clinic = load_config(config_path)
    if not clinic.stations:
        raise ConfigError(f"{config_path}: stations: a clinic needs at least one station")
    if clinic.bus.router_listen:
        # Refused here, not after the router's startup wait: an unenrolled clinic beyond
        # loopback, or an enrolled one whose router has no certificate.
        zenoh_config(clinic, router_identity(clinic), mode="router")
    for endpoint in clinic.bus.router_listen:
        # A second `up` of a running clinic would join the first one's router with a second
        # history service, scheduler and stations under the same ids.
        if (problem := _bind_error(endpoint)) is not None:
            raise GymError(
                f"cannot listen on {endpoint} ({problem}): is clinic {clinic.name!r} already "
                f"up? `rehab-gym clinic status -c {config_path}` tells"
            )
    specs = clinic_processes(
        config_path.resolve(),
        [s.id for s in clinic.stations],
        router=bool(clinic.bus.router_listen),
        dashboard_args=dashboard_args,
    )
    supervisor = Supervisor(specs, clinic.data_dir / "logs")

    def _supervise() -> None:
        # Another client can see a process up (and kill it) before this one does: the clinic
        # is supervised from its first second, not from when this wait ends.
        for note in supervisor.check():
            on_restart(note)
        if supervisor.given_up:
            raise TransportError(f"{', '.join(supervisor.given_up)} kept crashing at startup")
        if stop.is_set():
            raise TransportError("stopped before the clinic was up")

    coordinator = coordinator_identity(clinic)
    with supervisor, open_session(clinic, coordinator, wait_s=_STARTUP_S, stop=stop) as session:
        client = ClinicClient(session, clinic.name)
        expected = {"history/main", "scheduler/main"} | {f"station/{s.id}" for s in clinic.stations}
        if dashboard_args is not None:
            expected.add("dashboard/main")
        try:
            client.wait_until_alive(expected, _STARTUP_S, while_waiting=_supervise)
        except TransportError as err:
            raise TransportError(f"{err}; see the logs in {clinic.data_dir / 'logs'}") from None
        on_note(f"clinic {clinic.name!r} is up: {', '.join(sorted(expected))}")
        yield clinic, client, supervisor


class RouterRules:
    """Tells when the router's access-control rules (`acl.json`) changed on disk."""

    def __init__(self, clinic: ClinicConfig) -> None:
        self._path = clinic_security(clinic).acl_path
        self._seen = self._stamp()

    def _stamp(self) -> int | None:
        try:
            return self._path.stat().st_mtime_ns
        except FileNotFoundError:
            return None

    def changed(self) -> bool:
        """True once per change since the last call."""
        stamp = self._stamp()
        if stamp == self._seen:
            return False
        self._seen = stamp
        return True


class SessionOutcome:
    """What a finished (or abandoned) session left in the histories of its patients."""

    def __init__(
        self, final: SessionEvent | None, histories: dict[str, PatientHistory], session_id: str
    ) -> None:
        self.final = final
        self.histories = histories
        self.trials = [
            t for h in histories.values() for t in h.trials if t.session_id == session_id
        ]

    @property
    def history(self) -> PatientHistory:
        """The (first) patient's history."""
        return next(iter(self.histories.values()))


def session_patients(plan: SessionPlan | ClinicSessionPlan) -> list[str]:
    """The patients a plan is for."""
    return list(plan.patients) if isinstance(plan, ClinicSessionPlan) else [plan.patient_id]


def run_session(
    client: ClinicClient,
    plan: SessionPlan | ClinicSessionPlan,
    *,
    supervisor: Supervisor | None = None,
    on_trial: Callable[[TrialResult], None] = lambda _r: None,
    on_event: Callable[[SessionEvent], None] = lambda _e: None,
    on_schedule: Callable[[PatientSchedule], None] | None = None,
    timeout_s: float = 3600.0,
) -> SessionOutcome:
    """Submit `plan` and wait for its end, restarting crashed clinic processes meanwhile.

    After `timeout_s` it stops waiting (`final` is None): the session goes on in the clinic.
    """
    patients = session_patients(plan)
    follower = client.follow(
        plan.session_id, set(patients), on_trial=on_trial, on_event=on_event,
        on_schedule=on_schedule,
    )  # fmt: skip
    try:
        reply = client.submit(plan)
        if not reply.accepted:
            raise RefusedError(f"the scheduler refused session {plan.session_id}: {reply.reason}")
        deadline = time.monotonic() + timeout_s
        while (final := follower.wait(0.5)) is None and time.monotonic() < deadline:
            if supervisor is not None:
                supervisor.check()
    finally:
        follower.close()
    histories = {pid: _history_once_up(client, pid) for pid in patients}
    return SessionOutcome(final, histories, plan.session_id)


def _history_once_up(client: ClinicClient, patient_id: str, wait_s: float = 60.0) -> PatientHistory:
    """The patient's history, waiting out a history service that is restarting or slow: the
    session is over and its trials are filed, so the read is worth a wait, not an error."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return client.history(patient_id)
        except TransportError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(1.0)
