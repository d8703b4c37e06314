"""Session plan files (TOML): what a coordinator writes, validated field by field.

A clinic session (several patients, several stations, ADAPT's adaptive schedule):

```toml
session_id = "clinic-2026-12-13"
patients = ["p01", "p02", "p03"]
stations = ["adapt-1", "pneu-wrex-1", "theradrive-1"]
practice_trials = 12          # per patient, allocated over the tasks by eq. 14 of seed 000
test_trials = 2               # per task, in the pre-test and the post-test
interleave = "random"         # or "blocked"
tasks = []                    # task-bank names; empty: every task of the listed stations
[overrides]                   # the therapist's
excluded_tasks = ["adapt_wrist/faucet"]
max_difficulty = { "adapt_wrist/jar" = 2.0 }
```

A fixed block (one patient, one station, one task):

```toml
session_id = "s-2026-12-13-p01"
patient_id = "p01"
station_id = "theradrive-1"
task = "tracking"
mode = "position_adaptive"
trials = 6
trial_duration_s = 60
difficulty = 1.0
seed = 0
```
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import ValidationError

from protocols import ClinicSessionPlan, SessionPlan

from .config import format_validation_error
from .errors import ConfigError

__all__ = ["load_plan"]


def load_plan(path: str | Path) -> SessionPlan | ClinicSessionPlan:
    """Read a plan file (a clinic session if it lists `patients`); errors name the field."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such plan file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    model = ClinicSessionPlan if "patients" in raw else SessionPlan
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, str(path))) from None
