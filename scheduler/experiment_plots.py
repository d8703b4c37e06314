"""Figures of the schedules experiment (`scheduler.experiment`), written as PNG files."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_allocation", "plot_post_tests"]


def plot_post_tests(
    summaries: Mapping[str, Mapping[str, Sequence[tuple[float, float, float]]]], path: Path
) -> None:
    """Post-test success per task (panel) and session, one line and 95 % CI band per condition."""
    conditions = list(summaries)
    tasks = list(summaries[conditions[0]])
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.0 * len(tasks), 3.4), sharey=True)
    for ax, task in zip(np.atleast_1d(axes), tasks, strict=True):
        for condition in conditions:
            rows = np.array(summaries[condition][task])
            sessions = np.arange(1, len(rows) + 1)
            ax.plot(sessions, rows[:, 0], marker="o", label=condition)
            ax.fill_between(sessions, rows[:, 1], rows[:, 2], alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("session")
        ax.set_ylim(-0.02, 1.02)
    np.atleast_1d(axes)[0].set_ylabel("post-test success rate")
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_allocation(counts: np.ndarray, tasks: Sequence[str], path: Path) -> None:
    """Mean practice trials per task and session under eq. 14 ([patient, session, task])."""
    mean = counts.mean(axis=0)
    sessions = np.arange(1, mean.shape[0] + 1)
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    bottom = np.zeros(len(sessions))
    for j, task in enumerate(tasks):
        ax.bar(sessions, mean[:, j], bottom=bottom, label=task)
        bottom += mean[:, j]
    ax.set_xlabel("session")
    ax.set_ylabel("practice trials (adaptive)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
