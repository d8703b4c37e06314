"""The clinic configuration file (TOML), validated by pydantic.

Relative paths in the file are taken from the file's own folder, so a clinic folder can be
moved or copied whole. Every bad file gives exactly one `ConfigError`, whose lines each name
the file and the field that is wrong (`tests/property/test_loader_fuzz.py`).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import ConfigError
from .toml_errors import Loc, field_path, problem_lines, toml_line

__all__ = [
    "BusConfig",
    "ClinicConfig",
    "HistoryConfig",
    "RealtimeConfig",
    "SchedulerConfig",
    "SecurityConfig",
    "StationConfig",
    "format_validation_error",
    "load_config",
    "load_toml",
    "read_toml_text",
    "validate_toml",
]

M = TypeVar("M", bound=BaseModel)

Ident = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")]
Endpoint = Annotated[str, StringConstraints(pattern=r"^(tcp|udp|tls|quic)/[^\s]+:\d{1,5}$")]

DeviceKind = Literal["theradrive", "pneu_wrex", "adapt_wrist"]
_HOST = re.compile(r"^[A-Za-z0-9][A-Za-z0-9.\-]{0,252}$")


class _Section(BaseModel):
    # TOML has `nan` and `inf`: a timeout of `inf` validates `gt=0` but waits forever.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class BusConfig(_Section):
    """How every process reaches the Zenoh bus."""

    #: Endpoints the clinic's router listens on (`rehab-gym up` starts it). Empty: use an
    #: existing router (any zenohd) at `connect`.
    router_listen: tuple[Endpoint, ...] = ("tcp/127.0.0.1:7447",)
    #: Endpoints every other process connects to.
    connect: tuple[Endpoint, ...] = ("tcp/127.0.0.1:7447",)
    #: Other routers of this clinic that its router dials: a mesh of routers (one per host or
    #: site, each serving its own processes), which Zenoh routes between.
    router_connect: tuple[Endpoint, ...] = ()
    #: This host's router in the enrolment (`router.<name>`); each router of a mesh has its own.
    router_name: Ident = "main"
    #: Multicast scouting finds peers on the LAN; off so patient data stays where it is sent.
    multicast_scouting: bool = False
    #: Link lease: how soon a hung process's liveliness token disappears (docs/architecture.md §6).
    lease_ms: int = Field(default=1000, ge=100, le=60_000)


class RealtimeConfig(_Section):
    """What a `realtime` station's loop asks of the OS (`gym_core.realtime`); each request the
    OS refuses is one warning in the station's log, and the station runs without it."""

    #: Scheduling class of the loop thread: `fifo` (SCHED_FIFO), `rr` (SCHED_RR), `other`.
    scheduler: Literal["fifo", "rr", "other"] = "fifo"
    #: Real-time priority, 1-99 (above the kernel's threaded interrupts at 50 is not needed).
    priority: int = Field(default=40, ge=1, le=99)
    #: CPUs the loop thread may run on (empty: any).
    cpus: tuple[Annotated[int, Field(ge=0)], ...] = ()
    #: Lock the process's memory (`mlockall`): no page fault in the loop.
    lock_memory: bool = True
    #: Pause Python's cyclic garbage collector during a trial (it runs between trials).
    pause_collector: bool = True


class StationConfig(_Section):
    """One robot station process."""

    id: Ident
    device: DeviceKind
    #: `fast`: simulated time as fast as the CPU allows; `realtime`: paced to the wall clock.
    clock: Literal["fast", "realtime"] = "fast"
    #: With the `fast` clock: simulated time at most this many times the wall clock, the loop
    #: sleeping in between (a simulated trial watched live; a test that needs trials of a
    #: known wall length without burning a core). Unset: as fast as the CPU allows.
    fast_speed_limit: float | None = Field(default=None, gt=0.0, le=1000.0)
    #: Telemetry frames per second of device time (each carries the 1 kHz rows since the last).
    telemetry_hz: float = Field(default=20.0, gt=0.0, le=1000.0)
    #: Enter the safe state when the scheduler's liveliness token is gone this long.
    scheduler_timeout_s: float = Field(default=1.0, gt=0.0, le=60.0)
    #: OS real-time requests of the loop; used on the `realtime` clock only.
    realtime: RealtimeConfig = RealtimeConfig()
    #: The robot controller this station drives over a device link (`devices.link`), as
    #: ``udp://HOST:PORT``; unset: the simulated device in the station's own process.
    link: str | None = None
    #: A link reading older than this aborts the trial into the safe state (`SafetyError`).
    link_sensor_timeout_s: float = Field(default=0.05, gt=0.0, le=10.0)
    #: The robot enters its own safe state when it hears no command for this long.
    link_watchdog_s: float = Field(default=0.1, gt=0.0, le=10.0)

    @field_validator("link")
    @classmethod
    def _link_address(cls, value: str | None) -> str | None:
        if value is None:
            return None
        host, _, port = value.removeprefix("udp://").rpartition(":")
        valid_port = port.isdigit() and 0 < int(port) < 65536
        if not (value.startswith("udp://") and _HOST.match(host) and valid_port):
            raise ValueError(f"link must be udp://HOST:PORT with a port 1-65535, got {value!r}")
        return value

    @model_validator(mode="after")
    def _speed_limit_needs_the_fast_clock(self) -> StationConfig:
        if self.fast_speed_limit is not None and self.clock != "fast":
            raise ValueError(
                f"fast_speed_limit paces the fast clock only; this station's clock is {self.clock}"
            )
        return self

    @model_validator(mode="after")
    def _link_fields_need_a_link(self) -> StationConfig:
        given = {"link_sensor_timeout_s", "link_watchdog_s"} & self.model_fields_set
        if self.link is None and given:
            raise ValueError(f"{', '.join(sorted(given))} given without a link")
        return self


class HistoryConfig(_Section):
    """Where the patient histories live."""

    database: str = "history.sqlite"


class SchedulerConfig(_Section):
    """Session scheduling."""

    #: How long to wait for a station to come back before giving up on a session.
    station_wait_s: float = Field(default=120.0, gt=0.0)
    #: How long a station that lost a trial may stay gone before that trial runs on another
    #: station of its kind (longer than a supervised restart, shorter than `station_wait_s`).
    rerun_lost_after_s: float = Field(default=30.0, gt=0.0)

    @model_validator(mode="after")
    def _rerun_before_giving_up(self) -> SchedulerConfig:
        if self.rerun_lost_after_s >= self.station_wait_s:
            raise ValueError(
                f"rerun_lost_after_s ({self.rerun_lost_after_s:g} s) must be shorter than "
                f"station_wait_s ({self.station_wait_s:g} s): the session would be given up "
                "before a lost trial runs again"
            )
        return self


class SecurityConfig(_Section):
    """Where the clinic's enrolment lives (`rehab-gym security init` creates it)."""

    #: The security folder (CA, certificates, the router's rules); relative to the clinic
    #: file. Default: `<data_dir>/security`.
    dir: Path | None = None


class ClinicConfig(_Section):
    """A whole clinic: its bus, its stations, and where its data lives."""

    name: Ident = "clinic"
    data_dir: Path = Path("rehab-data")
    bus: BusConfig = BusConfig()
    history: HistoryConfig = HistoryConfig()
    scheduler: SchedulerConfig = SchedulerConfig()
    security: SecurityConfig = SecurityConfig()
    stations: tuple[StationConfig, ...] = ()

    @model_validator(mode="after")
    def _unique_station_ids(self) -> ClinicConfig:
        ids = [s.id for s in self.stations]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"station ids must be unique, repeated: {dupes}")
        return self

    def station(self, station_id: str) -> StationConfig:
        """The station with this id, or `ConfigError` listing the ids there are."""
        for station in self.stations:
            if station.id == station_id:
                return station
        known = ", ".join(f"{s.id} ({s.device})" for s in self.stations) or "none"
        raise ConfigError(
            f"stations: no station {station_id!r} in the clinic; its stations: {known}"
        )

    @property
    def security_dir(self) -> Path:
        """The clinic's security folder."""
        return self.security.dir or self.data_dir / "security"

    @property
    def history_path(self) -> Path:
        """Absolute path of the history database."""
        return self.data_dir / self.history.database


def format_validation_error(err: ValidationError, source: str) -> str:
    """One line per problem: `source: field.path: message`."""
    lines = []
    for problem in err.errors():
        where = ".".join(_field_name(p) for p in problem["loc"]) or "<root>"
        message = " ".join(str(problem["msg"]).split())
        lines.append(f"{source}: {where}: {message}")
    return "\n".join(lines)


def _field_name(part: object) -> str:
    """A key as a field path shows it: quoted when it would break the `file: field:` line."""
    text = str(part)
    plain = text.isprintable() and text.strip() == text and ": " not in text and "." not in text
    return text if plain and text else repr(text)


def read_toml_text(path: Path, what: str) -> tuple[dict[str, Any], str]:
    """The TOML table of a file and its text (for the lines of later errors), or one
    `ConfigError` naming the file, the line where TOML gives it, and what is wrong."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: <file>: no such {what}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: <file>: not UTF-8 text (byte {err.start})") from None
    except OSError as err:
        raise ConfigError(f"{path}: <file>: cannot read the {what}: {err.strerror}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        # Python 3.11's tomllib gives the line only in its message: "(at line 3, column 5)".
        line = re.search(r"at line (\d+)", str(err))
        at = f":{line.group(1)}" if line else ""
        raise ConfigError(f"{path}{at}: <file>: not valid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(f"{path}: <file>: not valid TOML: nested too deeply") from None
    _check_values(raw, str(path), (), raw, text)
    return raw, text


def _check_values(value: Any, source: str, loc: Loc, raw: Any, text: str) -> None:
    """Refuse `nan`, `inf` and NUL characters anywhere (pydantic's `Any` fields let them by)."""
    problem = None
    if isinstance(value, float) and not math.isfinite(value):
        problem = f"{value} is not a finite number"
    elif isinstance(value, str) and "\x00" in value:
        problem = "contains a NUL character"
    if problem is not None:
        line = toml_line(text, loc)
        where = f"{source}:{line}" if line is not None else source
        raise ConfigError(f"{where}: {field_path(loc, raw)}: {problem}")
    if isinstance(value, dict):
        for key, item in value.items():
            _check_values(key, source, loc, raw, text)
            _check_values(item, source, (*loc, key), raw, text)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_values(item, source, (*loc, i), raw, text)


def validate_toml(raw: dict[str, Any], path: Path, model: type[M], text: str | None = None) -> M:
    """Validate a TOML table read from `path`; one `ConfigError`, a line per bad field, each
    with the field's line in `text` where it has one, its stations named by id, and the rule
    in words (`gym_core.toml_errors`)."""
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        lines = problem_lines(err, str(path), model=model, raw=raw, text=text)
        raise ConfigError("\n".join(lines)) from None


def load_toml(path: Path, model: type[M], what: str) -> M:
    """Read a TOML file into `model`; `ConfigError` says which file, line and field."""
    raw, text = read_toml_text(path, what)
    return validate_toml(raw, path, model, text)


def load_config(path: str | Path) -> ClinicConfig:
    """Read and validate a clinic file; raise `ConfigError` naming the bad field."""
    path = Path(path)
    config = load_toml(path, ClinicConfig, "clinic file")
    data_dir = config.data_dir if config.data_dir.is_absolute() else path.parent / config.data_dir
    update: dict[str, object] = {"data_dir": data_dir.resolve()}
    if (folder := config.security.dir) is not None:
        folder = folder if folder.is_absolute() else path.parent / folder
        update["security"] = SecurityConfig(dir=folder.resolve())
    return config.model_copy(update=update)
