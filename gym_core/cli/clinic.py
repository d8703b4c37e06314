"""`rehab-gym up`, `clinic status` and `clinic down`: start the clinic, see it, stop it."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ..config import ClinicConfig, load_config
from ..errors import GymError
from ._common import DEFAULT_CONFIG, ConfigOpt, JsonOpt, console, coordinator_session, err_console

if TYPE_CHECKING:
    from ..clinic import RouterRules
    from ..supervisor import Supervisor

__all__ = ["clinic_app", "up"]

clinic_app = typer.Typer(
    help="The running clinic at a glance, and stopping it.", no_args_is_help=True
)


def up(config: Annotated[Path, typer.Argument(help="Clinic file (TOML).")]) -> None:
    """Start a whole clinic (router, history, scheduler, stations) and keep it running."""
    from ..clinic import RouterRules, running_clinic
    from ..clinic_pid import up_pid_file
    from ..processes import stop_on_signals

    def warn(note: str) -> None:
        err_console.print(f"[yellow]{note}[/]")

    stop = stop_on_signals()
    with running_clinic(config, on_note=console.print, on_restart=warn, stop=stop) as (
        clinic,
        _client,
        supervisor,
    ):
        console.print(
            f"logs in {clinic.data_dir / 'logs'}; Ctrl-C (or `rehab-gym clinic down`) stops it"
        )
        rules = RouterRules(clinic)
        with up_pid_file(clinic):
            _supervise(clinic, supervisor, rules, stop, warn)
    console.print("clinic stopped")


def _supervise(
    clinic: ClinicConfig,
    supervisor: Supervisor,
    rules: RouterRules,
    stop: threading.Event,
    warn: Callable[[str], None],
) -> None:
    """Until `stop`: restart what crashes, and the router when the enrolment changes."""
    while not stop.wait(1.0):
        for note in supervisor.check():
            warn(note)
        if rules.changed() and clinic.bus.router_listen:
            # The router reads its access-control rules only when it starts.
            warn("the clinic's enrolment changed (security add/revoke): restarting the router")
            supervisor.restart("router")
        if core := supervisor.essential_given_up:
            raise GymError(
                f"{', '.join(core)} kept crashing; stopping the clinic "
                f"(logs in {clinic.data_dir / 'logs'})"
            )


@clinic_app.command("down")
def clinic_down(config: ConfigOpt = DEFAULT_CONFIG) -> None:
    """Stop the clinic that `rehab-gym up` runs on this computer, and wait until it has."""
    from ..clinic_pid import stop_clinic

    pid = stop_clinic(load_config(config))
    console.print(f"clinic stopped (rehab-gym up, pid {pid})")


@clinic_app.command("status")
def clinic_status(config: ConfigOpt = DEFAULT_CONFIG, as_json: JsonOpt = False) -> None:
    """Every station: its state, patient, task and difficulty, and its health."""
    from ..client import ClinicClient
    from ..tables import clock_offsets, status_table

    clinic = load_config(config)
    with coordinator_session(clinic) as zsession:
        client = ClinicClient(zsession, clinic.name)
        alive = client.alive()
        statuses = client.station_statuses()
    if as_json:
        stations = {sid: s.model_dump() for sid, s in statuses.items()}
        offsets = clock_offsets(statuses)
        print(
            json.dumps(
                {"alive": sorted(alive), "stations": stations, "clock_offset_s": offsets},
                indent=2,
            )
        )
        return
    console.print(status_table(clinic, statuses, alive))
