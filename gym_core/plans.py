"""Session plan files (TOML): what a coordinator writes, validated field by field.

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

from protocols import SessionPlan

from .config import format_validation_error
from .errors import ConfigError

__all__ = ["load_plan"]


def load_plan(path: str | Path) -> SessionPlan:
    """Read a plan file; `ConfigError` names the field that is wrong."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such plan file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    try:
        return SessionPlan.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, str(path))) from None
