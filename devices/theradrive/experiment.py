"""Reproduction of §4.1 of seed 004 (simulated healthy versus stroke subjects), in fast mode.

Four trials on the simulated Haptic Theradrive, simulated time as fast as the CPU allows:
zero-impedance baselines of the healthy and the stroke arm (Fig. 8a), then ten minutes of
position-adaptive mode for each from a zero stiffness map (Fig. 8b-d, Fig. 9). Writes
`report.json` and the figures to `out_dir`; the same seed gives the same report.

A safety trip (velocity cap, torque limiter, current cap) ends its trial as the station would:
the trial is filed under `aborted_trials` with its reason and time, its metrics are None, a
`trip_<trial>.png` shows its last seconds, and the experiment goes on with the next trial.
Each seed is a new exercise (the phases of the four sines, §3.2 of seed 004) and new sensor
noise; `CONCLUSIONS` are the paper's claims that `gym_core.multiseed` counts over seeds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from devices.theradrive.adaptive import AdaptiveParams
from devices.theradrive.driver import TheradriveDriver
from devices.theradrive.experiment_claims import CONCLUSIONS
from devices.theradrive.experiment_plots import write_figures
from devices.theradrive.field import NODE_COUNT, node_angle_rad, stiffness_at
from devices.theradrive.limiter import derived_limits_nm
from devices.theradrive.patient import perturb_angle_rad
from devices.theradrive.program import TELEMETRY_CHANNELS
from devices.theradrive.sim import TheradriveSimParams
from gym_core.errors import SafetyError

__all__ = [
    "CONCLUSIONS",
    "HEALTHY_PATIENT",
    "STROKE_PATIENT",
    "TrialRun",
    "fit_first_order",
    "run_theradrive_experiment",
]

#: Healthy arm: no perturbation.
HEALTHY_PATIENT = {"impairment_a": 0.0, "impairment_b": 1.0, "phase_rad": 0.0}
#: Stroke arm: eq. 12 with its largest perturbation at ±1 rad (b = 2, phase 1, see patient.py);
#: a = 0.3 puts its zero-impedance RMS error (≈ 0.32 rad) near the paper's initial 0.307 rad.
STROKE_PATIENT = {"impairment_a": 0.3, "impairment_b": 2.0, "phase_rad": 1.0}
_BASELINE_S = 60.0
_ADAPT_S = 600.0
_DECIMATE = 10  # keep every 10th telemetry row (100 Hz) for analysis and figures
_COLUMN = {name: i for i, name in enumerate(TELEMETRY_CHANNELS)}


class TrialRun(NamedTuple):
    """One trial's telemetry (every 10th row), its final stiffness nodes, and its safety trip."""

    rows: np.ndarray
    nodes: tuple[float, ...]
    aborted: dict | None


def _run_trial(
    driver: TheradriveDriver,
    *,
    mode: str,
    patient: dict,
    duration_s: float,
    seed: int,
    progress: Callable[[float], None],
    stage: str,
) -> TrialRun:
    program = driver.start_trial(
        task="tracking",
        mode=mode,
        difficulty=1.0,
        duration_s=duration_s,
        seed=seed,
        patient=patient,
        learned_state=None,
    )
    ticks = round(duration_s / driver.device.control_period_s)
    rows = np.empty((ticks // _DECIMATE, len(TELEMETRY_CHANNELS)))
    aborted = None
    for tick in range(ticks):
        try:
            row = program.tick()
        except SafetyError as error:
            # The station files a tripped trial as aborted and goes on; so does the study.
            aborted = {
                "trial": stage,
                "reason": error.reason,
                "time_s": tick * driver.device.control_period_s,
                "message": str(error),
            }
            rows = rows[: tick // _DECIMATE]
            break
        if tick % _DECIMATE == 0 and tick // _DECIMATE < len(rows):
            rows[tick // _DECIMATE] = row
        if tick % 20000 == 0:
            progress(tick / ticks)
    progress(1.0)
    return TrialRun(rows, program.stiffness_nodes_nm_per_rad, aborted)


def fit_first_order(time_s: np.ndarray, value: np.ndarray) -> tuple[float, float]:
    """Least-squares fit of value ≈ v_ss·(1 − exp(−t/τ)) (start at 0); returns (τ in s, v_ss).

    For each τ on a 1-s grid from 1 to 2000 s, v_ss has a closed form; the best τ is kept.
    """
    taus = np.arange(1.0, 2000.0, 1.0)
    best = (math.inf, 0.0, 0.0)
    # Fitting all 1999 τ so, two threaded BLAS dot products each, cost 5-10 s of CPU a trial:
    # only the few τ that can be the best are fitted here, in grid order, as before.
    for tau in taus[_fit_candidates(time_s, value, taus)]:
        basis = 1.0 - np.exp(-time_s / tau)
        v_ss = float(basis @ value / (basis @ basis))
        residual = float(np.sum((value - v_ss * basis) ** 2))
        if residual < best[0]:
            best = (residual, float(tau), v_ss)
    return best[1], best[2]


def _fit_candidates(time_s: np.ndarray, value: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Mask of the `taus` whose least-squares residual may be the smallest.

    The residual is Σv² − (b·v)²/(b·b) for the basis b of each τ, here summed for blocks of τ in
    another order than `fit_first_order` sums it; the two differ by rounding, a few n·ε·Σv² at
    most (4e-14·Σv² measured at 60 000 samples), so every τ within a far wider margin of the
    smallest is kept, and so is any τ whose residual is not a finite number. The residuals of
    neighbouring τ differ by 1e-6·Σv² and more in the §4.1 fits: one τ or two are kept.
    """
    negative_t = -np.ascontiguousarray(time_s, dtype=float)
    contiguous = np.ascontiguousarray(value, dtype=float)
    sum_v2 = float(contiguous @ contiguous)
    residuals = np.empty(len(taus))
    for start in range(0, len(taus), 64):  # 64 bases of 60 000 samples: 30 MB at a time
        block = taus[start : start + 64]
        bases = 1.0 - np.exp(negative_t[None, :] / block[:, None])
        dot_bv = np.einsum("ij,j->i", bases, contiguous)
        dot_bb = np.einsum("ij,ij->i", bases, bases)
        with np.errstate(divide="ignore", invalid="ignore"):
            residuals[start : start + 64] = sum_v2 - dot_bv * dot_bv / dot_bb
    finite = residuals[np.isfinite(residuals)]
    margin = max(1e-9, 64 * len(contiguous) * np.finfo(float).eps) * sum_v2
    return ~(residuals > np.min(finite, initial=math.inf) + margin)


def _rms(rows: np.ndarray, start_s: float, stop_s: float) -> float:
    time_s = rows[:, _COLUMN["time_s"]]
    chosen = rows[(time_s >= start_s) & (time_s < stop_s), _COLUMN["tracking_error_rad"]]
    return float(np.sqrt(np.mean(chosen**2)))


def _gain_peaks(nodes: tuple[float, ...]) -> tuple[list[float], np.ndarray, np.ndarray]:
    """Most assistive (most negative) stiffness on each side of 0 rad, in the visited ±2 rad."""
    grid = np.linspace(-2.0, 2.0, 401)
    gains = np.array([stiffness_at(nodes, float(x)) for x in grid])
    negative, positive = grid < 0.0, grid > 0.0
    peaks = [
        float(grid[positive][np.argmin(gains[positive])]),
        float(grid[negative][np.argmin(gains[negative])]),
    ]
    return peaks, grid, gains


def _metric(
    value: float | list | None,
    paper: float | list | str,
    note: str,
    provenance: str = "reproduced",
    parameter: str | None = None,
) -> dict:
    entry = {"value": value, "paper": paper, "provenance": provenance, "note": note}
    if parameter is not None:
        entry["calibrated_parameter"] = parameter
    return entry


def run_theradrive_experiment(
    out_dir: Path,
    *,
    seed: int = 0,
    progress: Callable[[str, float], None] | None = None,
) -> dict:
    """Run the §4.1 reproduction, write `out_dir/report.json` and figures; return the report."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report_progress = progress or (lambda stage, fraction: None)
    driver = TheradriveDriver()
    total_s = 2 * _BASELINE_S + 2 * _ADAPT_S
    plan = [
        ("healthy_baseline", "zero_impedance", HEALTHY_PATIENT, _BASELINE_S),
        ("stroke_baseline", "zero_impedance", STROKE_PATIENT, _BASELINE_S),
        ("healthy_adaptive", "position_adaptive", HEALTHY_PATIENT, _ADAPT_S),
        ("stroke_adaptive", "position_adaptive", STROKE_PATIENT, _ADAPT_S),
    ]
    runs: dict[str, TrialRun] = {}
    done_s = 0.0
    for stage, mode, patient, duration_s in plan:

        def stage_progress(fraction: float, stage=stage, done_s=done_s, duration_s=duration_s):
            report_progress(stage, (done_s + fraction * duration_s) / total_s)

        # The same exercise (trajectory phases) for every trial of a seed, as in Fig. 8.
        runs[stage] = _run_trial(
            driver,
            mode=mode,
            patient=patient,
            duration_s=duration_s,
            seed=seed,
            progress=stage_progress,
            stage=stage,
        )
        done_s += duration_s
    report = _build_report(runs, seed=seed, driver=driver)
    write_figures(
        out_dir,
        runs=runs,
        report=report,
        columns=_COLUMN,
        gain_peaks=_gain_peaks,
        patient_target=_patient_target,
    )
    (out_dir / "report.json").write_text(json.dumps(report, indent=2, sort_keys=False) + "\n")
    report_progress("done", 1.0)
    return report


def _patient_target(stage: str, angle_rad: float) -> float:
    """The angle the simulated arm aims at in trial `stage` (eq. 12 of seed 004)."""
    patient = STROKE_PATIENT if stage.startswith("stroke") else HEALTHY_PATIENT
    return perturb_angle_rad(
        angle_rad, patient["impairment_a"], patient["impairment_b"], patient["phase_rad"]
    )


def _completed(run: TrialRun) -> np.ndarray | None:
    """The trial's rows, or None if a safety trip aborted it (its metrics are then None)."""
    return None if run.aborted else run.rows


def _build_report(runs: dict[str, TrialRun], *, seed: int, driver: TheradriveDriver) -> dict:
    ramp_s = 2.0
    healthy_base = _completed(runs["healthy_baseline"])
    stroke_base = _completed(runs["stroke_baseline"])
    healthy = _completed(runs["healthy_adaptive"])
    stroke = _completed(runs["stroke_adaptive"])
    column = _COLUMN["workspace_mean_stiffness_nm_per_rad"]
    healthy_tau, healthy_kss = (
        fit_first_order(healthy[:, 0], healthy[:, column]) if healthy is not None else (None, 0.0)
    )
    stroke_tau, stroke_kss = (
        fit_first_order(stroke[:, 0], stroke[:, column]) if stroke is not None else (None, 0.0)
    )
    peaks = _gain_peaks(runs["stroke_adaptive"].nodes)[0] if stroke is not None else None
    stroke_nodes = list(runs["stroke_adaptive"].nodes) if stroke is not None else None
    limits = derived_limits_nm(TheradriveSimParams().limiter)
    gamma = "AdaptiveParams.gain_nm_per_rad2_s (γ)"
    metrics = {
        "healthy_baseline_rms_rad": _metric(
            _rms(healthy_base, ramp_s, _BASELINE_S) if healthy_base is not None else None,
            0.058,
            "healthy arm, zero-impedance mode, 60 s after the 2-s start ramp; the arm and its "
            "gains are eq. 11's, but the drivetrain inertia was chosen where this comes close",
            "calibrated",
            "TheradriveSimParams.motor_inertia_kg_m2",
        ),
        "stroke_baseline_rms_rad": _metric(
            _rms(stroke_base, ramp_s, _BASELINE_S) if stroke_base is not None else None,
            "not given (Fig. 8a)",
            "stroke arm, zero-impedance mode; its a was chosen to put this near 0.307",
            "calibrated",
            "STROKE_PATIENT impairment_a",
        ),
        "healthy_adapted_rms_rad": _metric(
            _rms(healthy, _ADAPT_S - 60.0, _ADAPT_S) if healthy is not None else None,
            0.230,
            "last 60 s of 10 min position-adaptive mode; target 0.25 rad",
        ),
        "healthy_time_constant_s": _metric(
            healthy_tau,
            90.0,
            f"first-order fit of the workspace-mean stiffness (k_ss = {healthy_kss:.2f} N·m/rad); "
            "γ was chosen for this at seed 0, so across seeds it checks the first-order shape",
            "calibrated",
            gamma,
        ),
        "healthy_final_mean_stiffness_nm_per_rad": _metric(
            float(healthy[-1, column]) if healthy is not None else None,
            "resistive (> 0), value not given",
            "workspace mean (±135°) of the interpolated 17-node map at 10 min",
        ),
        "stroke_initial_rms_rad": _metric(
            _rms(stroke, 0.0, 30.0) if stroke is not None else None,
            0.307,
            "first 30 s of 10 min position-adaptive mode (the field starts at zero, so this is "
            "the zero-impedance error that impairment_a was fitted to at seed 0)",
            "calibrated",
            "STROKE_PATIENT impairment_a",
        ),
        "stroke_final_rms_rad": _metric(
            _rms(stroke, _ADAPT_S - 30.0, _ADAPT_S) if stroke is not None else None,
            0.265,
            "last 30 s of the same trial",
        ),
        "stroke_final_mean_stiffness_nm_per_rad": _metric(
            float(stroke[-1, column]) if stroke is not None else None,
            "assistive (< 0), Fig. 8d",
            "workspace mean (±135°) of the interpolated 17-node map at 10 min",
        ),
        "stroke_time_constant_s": _metric(
            stroke_tau,
            90.0,
            f"first-order fit, k_ss = {stroke_kss:.2f} N·m/rad (assistive < 0). Not reproduced: "
            "the mean drifts almost linearly, since the stroke arm's error falls only slowly with "
            "assistance and stays a little above 0.25 rad; the 12.6-s oscillation of Fig. 8d is "
            "reproduced",
            "calibrated",
            gamma,
        ),
        "stroke_gain_peak_positions_rad": _metric(
            peaks,
            [1.0, -1.3],
            "most assistive interpolated stiffness for θ > 0 and θ < 0 (within ±2 rad); the "
            "perturbation of eq. 12 peaks at ±1 rad. Peaks fall on nodes (π/8 = 0.39 rad apart). "
            "The update of §2.4.1 moves the nodes around the crank by the 3-s RMS error, so a "
            "node grows with the time the crank spends near it while the error is high: where "
            "an exercise's four phases keep the crank mostly near 0 rad, the peaks go there",
        ),
        "stroke_final_stiffness_nodes_nm_per_rad": _metric(
            stroke_nodes,
            "Fig. 9 (plot only)",
            f"{NODE_COUNT} nodes at {node_angle_rad(0):.3f} + i·π/8 rad",
        ),
        "limiter_min_torque_nm": _metric(
            limits[0],
            9.0,
            "eq. 6 in virtual-work form (no r_c) with Table 1; see limiter.py",
            "arithmetic",
        ),
        "limiter_max_torque_nm": _metric(
            limits[1],
            45.0,
            "eq. 7 with the spring force F_max at disengagement; see limiter.py",
            "arithmetic",
        ),
    }
    return {
        "experiment": "theradrive",
        "seed": seed,
        "parameters": _parameters(driver),
        "metrics": metrics,
        "aborted_trials": [run.aborted for run in runs.values() if run.aborted],
    }


def _parameters(driver: TheradriveDriver) -> dict:
    sim = driver.device.params
    adaptive = AdaptiveParams()
    return {
        "motor_inertia_kg_m2": {
            "value": sim.motor_inertia_kg_m2,
            "reason": "treadmill armature, lower end; the paper's PID is unstable with the arm "
            "above about 2.5e-4 (see sim.py)",
        },
        "viscous_damping_nm_s_per_rad": {
            "value": sim.viscous_damping_nm_s_per_rad,
            "reason": "motor and gearbox drag at the output, order of a treadmill motor's loss",
        },
        "friction_torque_nm": {
            "value": sim.friction_torque_nm,
            "reason": "0.616 A feedforward × 6.2 N·m/A",
        },
        "current_limit_a": {
            "value": sim.current_limit_a,
            "reason": "49.6 N·m at the output, just above the limiter's 48.2 N·m maximum",
        },
        "torque_limit_setting_nm": {
            "value": sim.limiter.torque_limit_nm,
            "reason": "paper requirement 3 (> 25 N·m); the simulation's setting is not given",
        },
        "load_cell_noise_n": {"value": sim.load_cell_noise_n, "reason": "assumed amplifier noise"},
        "adaptation_gain_nm_per_rad2_s": {
            "value": adaptive.gain_nm_per_rad2_s,
            "reason": "chosen at seed 0, where the healthy τ is 97 s; τ is not ∝ 1/γ (adaptive.py "
            "trials: 182 s at 0.15, 189 s at 0.3) and spreads 11-153 s over seeds 0-4: the "
            "+4 N·m/rad node bound and the 3-s RMS's lag behind the crank shape it as much",
        },
        "stiffness_bounds_nm_per_rad": {
            "value": [adaptive.min_stiffness_nm_per_rad, adaptive.max_stiffness_nm_per_rad],
            "reason": "resistive bound below the arm's crank stiffness (adaptive.py)",
        },
        "quadrant_window": {
            "value": "triangular, half-width π/4",
            "reason": "smooth 'quadrant' update",
        },
        "resist_saturation_rad": {
            "value": 0.25,
            "reason": "bounded repelling torque (field.py)",
        },
        "assist_damping_s": {"value": 0.1, "reason": "'small damper' c = 0.1 s·|k|"},
        "velocity_filter_hz": {"value": 30.0, "reason": "encoder differentiation (program.py)"},
        "start_ramp_s": {"value": 2.0, "reason": "start at rest at 0 rad (tracking.py)"},
        "stroke_patient": {
            "value": STROKE_PATIENT,
            "reason": "eq. 12 with b = 2, phase 1 rad: largest perturbation at ±1 rad; a fitted "
            "to the initial RMS 0.307 at seed 0 (Fig. 7's a = 0.25, b = 1 gives a stroke arm "
            "that needs no assistance in our model). The zero-impedance error it gives depends "
            "on the exercise: 0.18-0.33 rad over seeds 0-4",
        },
        "baseline_duration_s": {"value": _BASELINE_S, "reason": "about 5 trajectory periods"},
        "adaptive_duration_s": {"value": _ADAPT_S, "reason": "ten minutes, §3.2"},
    }
