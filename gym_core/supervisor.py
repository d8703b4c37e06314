"""Starts the clinic's processes, restarts the ones that crash, stops them all cleanly.

Each child is `rehab-gym <role> ...` in its own OS process and its own session group, so a
Ctrl-C in the coordinator's terminal reaches the supervisor only, which then stops the
children in reverse start order (SIGTERM, then SIGKILL after a grace period).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["SUPERVISOR_PID_ENV", "ProcessSpec", "Supervisor", "clinic_processes"]

log = logging.getLogger(__name__)

_GRACE_S = 5.0
_MAX_RESTARTS = 5
#: The supervisor's pid, in its children's environment: they stop when it is gone.
SUPERVISOR_PID_ENV = "REHAB_GYM_SUPERVISOR_PID"


@dataclass
class ProcessSpec:
    """One child: its name, its `rehab-gym` arguments, and whether to restart it on a crash.

    `essential`: the clinic cannot work without it (router, history, scheduler); a station or
    the dashboard may stay down.
    """

    name: str
    args: list[str]
    essential: bool = False
    restart: bool = True
    popen: subprocess.Popen[bytes] | None = field(default=None, repr=False)
    restarts: int = 0


def clinic_processes(
    config_path: Path,
    station_ids: list[str],
    *,
    router: bool,
    dashboard_args: list[str] | None = None,
) -> list[ProcessSpec]:
    """The processes of one clinic, in start order."""
    cfg = ["--config", str(config_path)]
    specs = [ProcessSpec("router", ["router", "run", *cfg], essential=True)] if router else []
    specs.append(ProcessSpec("history", ["history", "serve", *cfg], essential=True))
    specs.append(ProcessSpec("scheduler", ["scheduler", "run", *cfg], essential=True))
    specs += [ProcessSpec(f"station-{sid}", ["station", "run", sid, *cfg]) for sid in station_ids]
    if dashboard_args is not None:
        specs.append(ProcessSpec("dashboard", ["dashboard", *cfg, *dashboard_args]))
    return specs


class Supervisor:
    """Owns the child processes of one clinic; logs go to `log_dir/<name>.log`."""

    def __init__(self, specs: list[ProcessSpec], log_dir: Path) -> None:
        self.specs = specs
        self._log_dir = log_dir
        log_dir.mkdir(parents=True, exist_ok=True)

    def _spawn(self, spec: ProcessSpec) -> None:
        with (self._log_dir / f"{spec.name}.log").open("ab") as out:
            spec.popen = subprocess.Popen(
                [sys.executable, "-m", "gym_core.cli", *spec.args],
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1", SUPERVISOR_PID_ENV: str(os.getpid())},
            )

    def start(self) -> None:
        """Start every child in order."""
        for spec in self.specs:
            self._spawn(spec)

    def check(self) -> list[str]:
        """Restart crashed children (up to a limit); return a line for each one that died."""
        notes = []
        for spec in self.specs:
            code = spec.popen.poll() if spec.popen else None
            if code is None:
                continue
            if spec.restart and spec.restarts < _MAX_RESTARTS:
                spec.restarts += 1
                notes.append(f"{spec.name} exited with {code}; restart {spec.restarts}")
                self._spawn(spec)
            else:
                notes.append(f"{spec.name} exited with {code}; not restarted")
                spec.restart, spec.popen = False, None  # reported once, not at every check
        return notes

    @property
    def given_up(self) -> list[str]:
        """Names of the children that crashed too often to be restarted again."""
        return [spec.name for spec in self.specs if not spec.restart]

    @property
    def essential_given_up(self) -> list[str]:
        """The given-up children the clinic cannot work without."""
        return [spec.name for spec in self.specs if spec.essential and not spec.restart]

    def stop(self) -> None:
        """SIGTERM every child (last started first), then SIGKILL what is left after a grace."""
        running = [s.popen for s in reversed(self.specs) if s.popen and s.popen.poll() is None]
        for proc in running:
            proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + _GRACE_S
        for proc in running:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("pid %d did not stop in %.0f s; killing it", proc.pid, _GRACE_S)
                proc.kill()
                proc.wait()

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
