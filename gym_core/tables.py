"""Tables the coordinator reads on the terminal."""

from __future__ import annotations

from collections.abc import Iterable

from rich.table import Table

from protocols import TrialResult

__all__ = ["trial_table"]


def trial_table(trials: Iterable[TrialResult], *, title: str) -> Table:
    """A table of trial results (one row each)."""
    table = Table("trial", "station", "task", "mode", "status", "RMS error (rad)", title=title)
    for t in trials:
        rms = t.metrics.get("rms_error_rad")
        status = t.status if not t.abort_reason else f"{t.status}: {t.abort_reason}"
        table.add_row(
            t.trial_id, t.station_id, t.task, t.mode, status, "-" if rms is None else f"{rms:.3f}"
        )
    return table
