"""`rehab-gym demo`: a whole simulated clinic, one patient session, a summary.

The clinic's parts run as separate OS processes over Zenoh on 127.0.0.1 (router, history,
scheduler, one Haptic Theradrive station in fast simulated time, and a dashboard); the
patient is the simulated stroke arm of seed 004 §4.1, practising the sum-of-sines tracking
task in position-adaptive mode, so the stiffness map it learns carries from trial to trial.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from protocols import PatientRecord, SessionPlan, TrialResult

from .clinic import free_port, run_session, running_clinic, viewer_url, write_clinic_file
from .config import load_config
from .errors import GymError
from .history import HistoryStore
from .tables import trial_table

__all__ = ["DEMO_PATIENT", "THERADRIVE_STROKE_ARM", "run_demo"]


#: The stroke arm of seed 004 §4.1 as devices/theradrive reproduces it: eq. 12 with its largest
#: perturbation at +-1 rad (b = 2 rad, phase 1 rad), sized so that the zero-impedance RMS error is
#: near the paper's 0.307 rad. Keys are "<device kind>.<parameter>" (scheduler.link.device_patient).
THERADRIVE_STROKE_ARM = {
    "theradrive.impairment_a": 0.3,
    "theradrive.impairment_b": 2.0,
    "theradrive.phase_rad": 1.0,
}

DEMO_PATIENT = PatientRecord(
    patient_id="demo-stroke-01",
    name="Simulated stroke arm of seed 004 §4.1",
    fugl_meyer=29,
    simulation=THERADRIVE_STROKE_ARM,
)


def run_demo(
    data_dir: Path,
    *,
    trials: int,
    trial_duration_s: float,
    console: Console,
    dashboard: bool = True,
) -> dict[str, Any]:
    """Run the demo clinic and session; return the summary (also printed as a table).

    With `dashboard`, a dashboard process records the session to an .rrd file and serves the
    web viewer on 127.0.0.1 while the clinic runs.
    """
    data_dir = data_dir.resolve()
    config_path = write_clinic_file(
        data_dir, name="demo", stations=[("theradrive-1", "theradrive")]
    )
    clinic = load_config(config_path)
    with HistoryStore(clinic.history_path) as store:
        store.put_patient(DEMO_PATIENT)
    plan = SessionPlan(
        session_id=f"demo-{datetime.now(UTC):%Y%m%dT%H%M%S}",
        patient_id=DEMO_PATIENT.patient_id,
        station_id="theradrive-1",
        task="tracking",
        mode="position_adaptive",
        trials=trials,
        trial_duration_s=trial_duration_s,
    )
    console.print(f"starting the demo clinic in {data_dir} (processes over Zenoh on 127.0.0.1)")
    recording = clinic.data_dir / "recordings" / f"{plan.session_id}.rrd"
    dashboard_args = None
    if dashboard:
        grpc, web = free_port(), free_port()
        dashboard_args = [
            "--save", str(recording), "--web", "--grpc-port", str(grpc), "--web-port", str(web),
        ]  # fmt: skip
        console.print(f"live dashboard: {viewer_url(grpc_port=grpc, web_port=web)}")
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    )
    with (
        running_clinic(config_path, on_note=console.print, dashboard_args=dashboard_args) as (
            _clinic,
            client,
            supervisor,
        ),
        progress,
    ):
        bar = progress.add_task(f"session {plan.session_id}", total=trials)

        def on_trial(result: TrialResult) -> None:
            rms = result.metrics.get("rms_error_rad", float("nan"))
            progress.console.print(f"  {result.trial_id}: {result.status}, RMS error {rms:.3f} rad")
            if result.status == "completed":
                progress.advance(bar)

        outcome = run_session(client, plan, supervisor=supervisor, on_trial=on_trial)
    if outcome.final is None or outcome.final.event != "completed":
        detail = outcome.final.detail if outcome.final else "timed out"
        raise GymError(
            f"demo session did not complete: {detail}; logs in {clinic.data_dir / 'logs'}"
        )
    console.print(trial_table(outcome.trials, title=f"session {plan.session_id}"))
    summary = {
        "clinic": clinic.name,
        "session_id": plan.session_id,
        "patient_id": plan.patient_id,
        "trials": [
            {
                "trial_id": t.trial_id,
                "status": t.status,
                "success": t.success,
                "mode": t.mode,
                "metrics": t.metrics,
                "raw_data_path": t.raw_data_path,
            }
            for t in outcome.trials
        ],
        "data_dir": str(clinic.data_dir),
        "history_database": str(clinic.history_path),
        "logs": str(clinic.data_dir / "logs"),
        "recording": str(recording) if dashboard else None,
    }
    console.print(f"data: {clinic.data_dir}  (history: {clinic.history_path})")
    console.print(f"its history: rehab-gym history show {plan.patient_id} -c {config_path}")
    if dashboard:
        console.print(f"replay the session: rehab-gym replay {recording}")
    return summary
