"""Progress bars for long work (experiments, sessions) on the terminal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

__all__ = ["progress_reporter"]


@contextmanager
def progress_reporter(console: Console) -> Iterator[Callable[[str, float], None]]:
    """Yield `report(stage, fraction_done)` that drives one progress bar."""
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as progress:
        task = progress.add_task("starting", total=1.0)

        def report(stage: str, fraction: float) -> None:
            progress.update(task, description=stage, completed=min(max(fraction, 0.0), 1.0))

        yield report
