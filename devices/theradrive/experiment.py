"""Reproduction of §4.1 of seed 004 (simulated healthy versus stroke subjects), in fast mode.

Four trials on the simulated Haptic Theradrive, simulated time as fast as the CPU allows:
zero-impedance baselines of the healthy and the stroke arm (Fig. 8a), then ten minutes of
position-adaptive mode for each from a zero stiffness map (Fig. 8b-d, Fig. 9). Writes
`report.json` and the figures to `out_dir`; the same seed gives the same report.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from devices.theradrive.adaptive import AdaptiveParams
from devices.theradrive.driver import TheradriveDriver
from devices.theradrive.experiment_plots import write_figures
from devices.theradrive.field import NODE_COUNT, node_angle_rad, stiffness_at
from devices.theradrive.limiter import derived_limits_nm
from devices.theradrive.program import TELEMETRY_CHANNELS
from devices.theradrive.sim import TheradriveSimParams

__all__ = ["HEALTHY_PATIENT", "STROKE_PATIENT", "fit_first_order", "run_theradrive_experiment"]

#: Healthy arm: no perturbation.
HEALTHY_PATIENT = {"impairment_a": 0.0, "impairment_b": 1.0, "phase_rad": 0.0}
#: Stroke arm: eq. 12 with its largest perturbation at ±1 rad (b = 2, phase 1, see patient.py);
#: a = 0.3 puts its zero-impedance RMS error (≈ 0.32 rad) near the paper's initial 0.307 rad.
STROKE_PATIENT = {"impairment_a": 0.3, "impairment_b": 2.0, "phase_rad": 1.0}
_BASELINE_S = 60.0
_ADAPT_S = 600.0
_DECIMATE = 10  # keep every 10th telemetry row (100 Hz) for analysis and figures
_COLUMN = {name: i for i, name in enumerate(TELEMETRY_CHANNELS)}


def _run_trial(
    driver: TheradriveDriver,
    *,
    mode: str,
    patient: dict,
    duration_s: float,
    seed: int,
    progress: Callable[[float], None],
) -> tuple[np.ndarray, tuple[float, ...]]:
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
    for tick in range(ticks):
        row = program.tick()
        if tick % _DECIMATE == 0 and tick // _DECIMATE < len(rows):
            rows[tick // _DECIMATE] = row
        if tick % 20000 == 0:
            progress(tick / ticks)
    progress(1.0)
    return rows, program.stiffness_nodes_nm_per_rad


def fit_first_order(time_s: np.ndarray, value: np.ndarray) -> tuple[float, float]:
    """Least-squares fit of value ≈ v_ss·(1 − exp(−t/τ)) (start at 0); returns (τ in s, v_ss).

    For each τ on a 1-s grid from 1 to 2000 s, v_ss has a closed form; the best τ is kept.
    """
    best = (math.inf, 0.0, 0.0)
    for tau in np.arange(1.0, 2000.0, 1.0):
        basis = 1.0 - np.exp(-time_s / tau)
        v_ss = float(basis @ value / (basis @ basis))
        residual = float(np.sum((value - v_ss * basis) ** 2))
        if residual < best[0]:
            best = (residual, float(tau), v_ss)
    return best[1], best[2]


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


def _metric(value: float | list, paper: float | list | str, note: str) -> dict:
    return {"value": value, "paper": paper, "note": note}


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
    runs: dict[str, tuple[np.ndarray, tuple[float, ...]]] = {}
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
        )
        done_s += duration_s
    report = _build_report(runs, seed=seed, driver=driver)
    write_figures(out_dir, runs=runs, report=report, columns=_COLUMN, gain_peaks=_gain_peaks)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2, sort_keys=False) + "\n")
    report_progress("done", 1.0)
    return report


def _build_report(runs: dict, *, seed: int, driver: TheradriveDriver) -> dict:
    ramp_s = 2.0
    healthy = runs["healthy_adaptive"][0]
    stroke, stroke_nodes = runs["stroke_adaptive"]
    column = _COLUMN["workspace_mean_stiffness_nm_per_rad"]
    healthy_tau, healthy_kss = fit_first_order(healthy[:, 0], healthy[:, column])
    stroke_tau, stroke_kss = fit_first_order(stroke[:, 0], stroke[:, column])
    peaks, _, _ = _gain_peaks(stroke_nodes)
    limits = derived_limits_nm(TheradriveSimParams().limiter)
    metrics = {
        "healthy_baseline_rms_rad": _metric(
            _rms(runs["healthy_baseline"][0], ramp_s, _BASELINE_S),
            0.058,
            "healthy arm, zero-impedance mode, 60 s after the 2-s start ramp",
        ),
        "stroke_baseline_rms_rad": _metric(
            _rms(runs["stroke_baseline"][0], ramp_s, _BASELINE_S),
            "not given (Fig. 8a)",
            "stroke arm, zero-impedance mode; its a was chosen to put this near 0.307",
        ),
        "healthy_adapted_rms_rad": _metric(
            _rms(healthy, _ADAPT_S - 60.0, _ADAPT_S),
            0.230,
            "last 60 s of 10 min position-adaptive mode; target 0.25 rad",
        ),
        "healthy_time_constant_s": _metric(
            healthy_tau,
            90.0,
            f"first-order fit of the workspace-mean stiffness (k_ss = {healthy_kss:.2f} N·m/rad, "
            "resistive); γ was chosen for this, so it checks the first-order shape",
        ),
        "healthy_final_mean_stiffness_nm_per_rad": _metric(
            float(healthy[-1, column]),
            "resistive (> 0), value not given",
            "workspace mean (±135°) of the interpolated 17-node map at 10 min",
        ),
        "stroke_initial_rms_rad": _metric(
            _rms(stroke, 0.0, 30.0),
            0.307,
            "first 30 s of 10 min position-adaptive mode",
        ),
        "stroke_final_rms_rad": _metric(
            _rms(stroke, _ADAPT_S - 30.0, _ADAPT_S),
            0.265,
            "last 30 s of the same trial",
        ),
        "stroke_time_constant_s": _metric(
            stroke_tau,
            90.0,
            f"first-order fit, k_ss = {stroke_kss:.2f} N·m/rad (assistive < 0). Not reproduced: "
            "the mean drifts almost linearly, since the stroke arm's error falls only slowly with "
            "assistance and stays a little above 0.25 rad; the 12.6-s oscillation of Fig. 8d is "
            "reproduced",
        ),
        "stroke_gain_peak_positions_rad": _metric(
            peaks,
            [1.0, -1.3],
            "most assistive interpolated stiffness for θ > 0 and θ < 0 (within ±2 rad); the "
            "perturbation of eq. 12 peaks at ±1 rad. Peaks fall on nodes (π/8 = 0.39 rad apart); "
            "as in Fig. 9 the θ > 0 peak is the larger (better mechanical advantage there)",
        ),
        "stroke_final_stiffness_nodes_nm_per_rad": _metric(
            list(stroke_nodes),
            "Fig. 9 (plot only)",
            f"{NODE_COUNT} nodes at {node_angle_rad(0):.3f} + i·π/8 rad",
        ),
        "limiter_min_torque_nm": _metric(
            limits[0],
            9.0,
            "eq. 6 in virtual-work form (no r_c) with Table 1; see limiter.py",
        ),
        "limiter_max_torque_nm": _metric(
            limits[1],
            45.0,
            "eq. 7 with the spring force F_max at disengagement; see limiter.py",
        ),
    }
    return {
        "experiment": "theradrive",
        "seed": seed,
        "parameters": _parameters(driver),
        "metrics": metrics,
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
            "reason": "gives τ near 90 s (adaptive.py)",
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
            "to the initial RMS 0.307 (Fig. 7's a = 0.25, b = 1 gives a stroke arm that needs "
            "no assistance in our model)",
        },
        "baseline_duration_s": {"value": _BASELINE_S, "reason": "about 5 trajectory periods"},
        "adaptive_duration_s": {"value": _ADAPT_S, "reason": "ten minutes, §3.2"},
    }
