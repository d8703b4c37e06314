"""Patient histories out of the clinic: CSV (one row per trial) and JSON (everything)."""

from __future__ import annotations

import csv
import io

from protocols import PatientHistory

__all__ = ["history_csv", "history_json"]

_COLUMNS = (
    "trial_id", "session_id", "session_index", "trial_index", "phase", "patient_id",
    "station_id", "device_kind", "task", "mode", "difficulty", "status", "success",
    "abort_reason", "started_at", "ended_at", "device_duration_s", "raw_data_path",
)  # fmt: skip


def history_csv(history: PatientHistory) -> str:
    """One row per trial; every metric any trial reported gets a `metric.<name>` column."""
    metrics = sorted({name for t in history.trials for name in t.metrics})
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow([*_COLUMNS, *(f"metric.{m}" for m in metrics)])
    for trial in history.trials:
        fields = trial.model_dump()
        writer.writerow([fields[c] for c in _COLUMNS] + [trial.metrics.get(m, "") for m in metrics])
    return out.getvalue()


def history_json(history: PatientHistory) -> str:
    """The whole history: patient, trials (with learned state) and the latest learned state."""
    return history.model_dump_json(indent=2)
