"""Figures of the seed-000 reproduction (matplotlib Agg canvas, no pyplot, PNG files).

* `plot_task_model`: Fig. 6b / 7b: training torque against angle, the model's turning and
  releasing torque, and the receptive fields' weights (eq. 2) underneath;
* `plot_init_d_sweep`: the field count of Fig. 6b / 7b and the held-out error against RFWR's
  initial distance metric init_D, which seed 000 does not give;
* `plot_velocity_slice`: Fig. 6c / 7c: torque against velocity near one angle, data and model
  (the modified Karnopp shape of Fig. 4);
* `plot_rendering`: Fig. 8 / 9: the rendered trajectory (torque against angle) over the model
  scaled by Diff (eq. 6), one panel per difficulty;
* `plot_protocol`: Fig. 10: the task schedules of both sessions and the difficulty of eq. 15.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from devices.adapt_wrist.karnopp import TaskModel
from devices.adapt_wrist.real_tools import Recording

__all__ = [
    "plot_init_d_sweep",
    "plot_protocol",
    "plot_rendering",
    "plot_task_model",
    "plot_velocity_slice",
]

_SPEED_RAD_S = 0.5  # the velocity at which the turning / releasing model curves are drawn


def _figure(rows: int, cols: int, size: tuple[float, float], **kw):
    """A figure on the Agg canvas (no pyplot state, so nothing global to close)."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, **kw)


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def plot_task_model(path: Path, task: str, model: TaskModel, rec: Recording) -> None:
    """Training data, model curves for both directions, and the weight functions."""
    fig, (top, bottom) = _figure(2, 1, (7, 6), sharex=True, height_ratios=(3, 1))
    top.scatter(rec.angle_rad, rec.torque_nm, s=2, c="0.6", label="training data")
    angles = np.linspace(rec.angle_rad.min(), rec.angle_rad.max(), 200)
    for speed, style in ((_SPEED_RAD_S, "C0"), (-_SPEED_RAD_S, "C3")):
        torque = [model.torque_nm(a, speed) for a in angles]
        top.plot(angles, torque, style, label=f"model at {speed:+.1f} rad/s")
    top.set_ylabel("torque (N·m)")
    top.set_title(f"{task}: RFWR model with {model.fields.n_fields} receptive fields")
    top.legend(loc="best", fontsize=8)
    weights = np.array([model.fields.weights(np.array([a])) for a in angles])
    bottom.plot(angles, weights, lw=1)
    bottom.set_xlabel("angle (rad)")
    bottom.set_ylabel("w_k (eq. 2)")
    _save(fig, path)


def plot_init_d_sweep(path: Path, sweeps: dict[str, dict], paper: dict[str, int], shipped) -> None:
    """Per task: fields (left axis) and held-out RMS (right) against init_D, log scale."""
    fig, axes = _figure(1, len(sweeps), (5 * len(sweeps), 3.8), squeeze=False)
    for ax, (task, sweep) in zip(axes[0], sweeps.items(), strict=True):
        d = sweep["init_d_per_rad2"]
        ax.semilogx(d, sweep["fields"], "o-", color="C0", label="receptive fields")
        ax.axhline(paper[task], color="C0", ls="--", lw=1, label=f"paper: {paper[task]}")
        ax.axvline(shipped[task], color="0.5", ls=":", lw=1, label="shipped init_D")
        ax.set_xlabel("init_D (rad⁻²)")
        ax.set_ylabel("receptive fields", color="C0")
        ax.set_title(task)
        err = ax.twinx()
        rms = np.asarray(sweep["heldout_rms_nm"]) * 1e3
        err.semilogx(d, rms, "s-", color="C3", ms=4, label="held-out RMS")
        err.set_ylabel("held-out RMS (mN·m)", color="C3")
        err.set_ylim(0.0, 1.3 * rms.max())
        handles = ax.get_legend_handles_labels()[0] + err.get_legend_handles_labels()[0]
        ax.legend(handles=handles, loc="upper left", fontsize=8)
    _save(fig, path)


def plot_velocity_slice(
    path: Path, task: str, model: TaskModel, rec: Recording, angle_rad: float, half_rad: float
) -> None:
    """Torque against velocity at `angle_rad`: data within ±`half_rad` and the model."""
    near = np.abs(rec.angle_rad - angle_rad) < half_rad
    fig, ax = _figure(1, 1, (6, 4))
    inertia = model.inertia_kg_m2 * rec.acceleration_rad_s2[near]
    ax.scatter(rec.velocity_rad_s[near], rec.torque_nm[near] - inertia, s=6, c="0.5", label="data")
    speeds = np.linspace(-10.0, 10.0, 801)
    ax.plot(speeds, [model.torque_nm(angle_rad, v) for v in speeds], "C0", label="model")
    ax.set_xlabel("velocity (rad/s)")
    ax.set_ylabel("torque − Î·acc (N·m)")
    ax.set_title(f"{task} at {angle_rad:+.2f} rad (modified Karnopp, Fig. 4)")
    ax.legend(loc="best", fontsize=8)
    _save(fig, path)


def plot_rendering(path: Path, task: str, model: TaskModel, runs: dict[float, np.ndarray]) -> None:
    """One panel per Diff: trajectory rows (angle, velocity, torque) over the scaled model."""
    fig, axes = _figure(1, len(runs), (4 * len(runs), 3.6), sharey=True)
    for ax, (diff, rows) in zip(np.atleast_1d(axes), runs.items(), strict=True):
        angles = np.linspace(rows[:, 0].min() - 0.05, rows[:, 0].max() + 0.05, 150)
        for speed, style in ((_SPEED_RAD_S, "C0"), (-_SPEED_RAD_S, "C3")):
            ax.plot(angles, [model.torque_nm(a, speed, diff) for a in angles], style, lw=1)
        ax.scatter(rows[:, 0], rows[:, 2], s=1, c=rows[:, 1], cmap="coolwarm", vmin=-2, vmax=2)
        ax.set_title(f"{task}, Diff = {diff:g}")
        ax.set_xlabel("angle (rad)")
    np.atleast_1d(axes)[0].set_ylabel("hand torque (N·m)")
    _save(fig, path)


def plot_protocol(path: Path, trials: list[dict], tasks: tuple[str, ...]) -> None:
    """Fig. 10: which task each trial was, and the difficulty of each practice trial."""
    fig, (top, bottom) = _figure(2, 1, (9, 6), sharex=True)
    index = np.arange(len(trials))
    colour = {"session1": "C0", "posttest": "C7", "pretest": "C8", "session2": "C1"}
    for block, c in colour.items():
        mask = np.array([t["block"] == block for t in trials])
        rows = [tasks.index(t["task"]) for t, m in zip(trials, mask, strict=True) if m]
        top.scatter(index[mask], rows, s=8, c=c, label=block)
    top.set_yticks(range(len(tasks)), tasks)
    top.legend(loc="upper right", fontsize=7, ncols=4)
    for k, task in enumerate(tasks):
        pts = [(i, t["difficulty"]) for i, t in enumerate(trials) if t["task"] == task]
        bottom.plot(*zip(*pts, strict=True), f"C{k}.-", ms=3, lw=0.8, label=task)
    bottom.set_xlabel("trial")
    bottom.set_ylabel("Diff (eq. 15; tests at 1)")
    bottom.legend(loc="best", fontsize=8)
    _save(fig, path)
