"""Reproduction of seed 000 (Choi et al., ADAPT, IEEE T-RO 2009), §III-B to §IV.

`run_adapt_experiment(out_dir, seed=...)` writes `report.json` and PNG figures:
1. task models (§III-B, Fig. 6-7): the doorknob, jar (and faucet) models are trained by RFWR
   over local Karnopp models on recordings of the simulated real tools; receptive-field
   counts, held-out prediction error, torque-velocity slices at -1.5 rad and 0.2 rad;
2. rendering (Fig. 8-9): a healthy simulated subject turns the doorknob and closes and opens
   the jar through the station (admittance controller of eq. 7-12) at Diff = 0.5, 1 and 2; the
   error between the trajectory and the scaled model surface is reported;
3. the 180-trial protocol of §IV through the station's driver: session 1 (30 trials per task,
   random order, Diff by eq. 15), a 30-trial post-test and a 30-trial pre-test at Diff = 1
   (10 per task, errors = failures), session 2 (90 trials allocated by eq. 14, Diff by eq. 15);
   a calibrated simulated patient (`patient.PatientParams` defaults) stands for the subject.
Every trial runs on the MuJoCo robot with the real tool changes, in fast simulated time.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from devices.adapt_wrist import plots
from devices.adapt_wrist.admittance import AdmittanceParams
from devices.adapt_wrist.driver import AdaptWristDriver
from devices.adapt_wrist.experiment_claims import CONCLUSIONS, provenance
from devices.adapt_wrist.identification import LearnedModels, learn_current_models
from devices.adapt_wrist.karnopp import TaskModel, karnopp_features
from devices.adapt_wrist.patient import CALIBRATION, PatientParams
from devices.adapt_wrist.real_tools import REAL_TOOLS
from devices.adapt_wrist.sim import AdaptWristSim
from devices.adapt_wrist.task_models import (
    TRAINING,
    init_d_sweep,
    train_task_models,
    truth_heldout_rms_nm,
)
from gym_core.errors import SafetyError
from scheduler.adaptive import allocate_trials, update_difficulty
from scheduler.task_bank import DEFAULT_TASK_BANK, TaskSpec

__all__ = ["CONCLUSIONS", "PROTOCOL_TASKS", "run_adapt_experiment"]

#: The three tasks of §IV, in the order of eq. 14's tie-break.
PROTOCOL_TASKS = ("jar", "doorknob", "doorbell")
_DIFF_LEVELS = (0.5, 1.0, 2.0)
_SLICES = {"doorknob": (-1.5, 0.05), "jar": (0.2, 0.01)}  # Fig. 6c and 7c
_PAPER_FIELDS = {"doorknob": 15, "jar": 18}  # Fig. 6b and 7b
#: init_D of the sweep, as multiples of the shipped value: x0.5 to x8 in steps of sqrt(2).
_INIT_D_FACTORS = tuple(float(2.0 ** (k / 2)) for k in range(-2, 7))
#: Eq. 15 per task: (P_ref, alpha); α > 0 for the rotary tasks, α < 0 for the doorbell.
_EQ15 = {"doorknob": (1.2, 0.5), "jar": (0.55, 1.0), "doorbell": (12.0, -0.03)}
_DIFFICULTY_BOUNDS = (0.1, 4.0)
#: The clinic scheduler's ADAPT task specs with this patient's eq. 15 values: the reproduction
#: runs the scheduler's own eq. 14 and eq. 15 (`scheduler.adaptive`), not a copy.
_SPECS: dict[str, TaskSpec] = {
    spec.task: spec.model_copy(
        update={
            "p_ref": _EQ15[spec.task][0],
            "alpha": _EQ15[spec.task][1],
            "difficulty_min": _DIFFICULTY_BOUNDS[0],
            "difficulty_max": _DIFFICULTY_BOUNDS[1],
        }
    )
    for spec in DEFAULT_TASK_BANK
    if spec.device_kind == "adapt_wrist" and spec.task in PROTOCOL_TASKS
}
_HEALTHY = {
    "doorknob_capacity_nm": 1.6,
    "jar_capacity_nm": 1.6,
    "doorbell_capacity_n": 30.0,
    "initial_deficit": 0.0,
    "effort_noise": 0.0,
}
_MOVING_RAD_S = 0.2


def _parameters() -> dict:
    """Every value chosen where the paper is silent, with its reason."""

    def p(value, reason: str) -> dict:
        return {"value": value, "reason": reason}

    return {
        "training": p(
            {k: v.model_dump() for k, v in TRAINING.items()},
            "RFWR meta-parameters, zero-velocity band and cycles (task_models.TRAINING); w_gen "
            "0.1 and w_prune 0.9 as in Schaal & Atkeson 1998, metric rate 250 and penalty 1e-7 "
            "on range-normalised data as in Schaal's rfwr.m, init_d chosen per tool",
        ),
        "eq15_reference_and_alpha": p(
            _EQ15,
            "P_ref 'close to the maximum the subject could exert' (§IV) for the simulated "
            "patient; α signs as §IV says (negative for the doorbell)",
        ),
        "difficulty_bounds": p(
            list(_DIFFICULTY_BOUNDS), "scheduler.adaptive.update_difficulty clips eq. 15"
        ),
        "test_difficulty": p(
            1.0, "§IV: failures 'at the specific difficulty'; Diff = 1 is the real tool"
        ),
        "patient": p(PatientParams().model_dump(), "calibrated, see patient.py"),
        "patient_success_at_tests": p(CALIBRATION, "targets the paper's errors 8·7, 5·5, 3·3"),
        "rendering_subject": p(_HEALTHY, "a healthy subject, as in §IV (one healthy male)"),
        "display_inertia_floor_kg_m2": p(
            AdmittanceParams().min_display_inertia_kg_m2,
            "virtual-tool inertia floor (driver.py explains the doorknob overshoot at 0.02)",
        ),
        "fast_mode_clock": p(
            "simulated", "trials run unpaced; the loop watchdog reads the simulated clock"
        ),
        "surface_error_velocity_rad_s": p(
            _MOVING_RAD_S, "rendering error over samples moving faster than this (stick excluded)"
        ),
    }


def _models(seed: int) -> tuple[LearnedModels, dict]:
    trained = train_task_models(seed)
    currents = learn_current_models(AdaptWristSim(), seed=seed)
    tasks = {task: model for task, (model, _, _) in trained.items()}
    errors = {task: err for task, (_, _, err) in trained.items()}
    return LearnedModels(tasks, currents, errors), trained


def _fast_driver(models: LearnedModels) -> AdaptWristDriver:
    """A driver in fast mode: the loop watchdog reads the simulated clock (see `driver`)."""
    device = AdaptWristSim()
    return AdaptWristDriver(device, models=models, wall_clock=lambda: device.time_s)


def _run_trial(
    driver: AdaptWristDriver, task: str, diff: float, seed: int, *, keep: bool, **kw
) -> tuple:
    """(outcome, telemetry rows if `keep` else their count, safety reason or "")."""
    duration_s = driver.min_duration_s(task) + 1.0
    program = driver.start_trial(task=task, difficulty=diff, duration_s=duration_s, seed=seed, **kw)
    rows, ticks, aborted = [], 0, ""
    try:
        while not program.done:
            row = program.tick()
            ticks += 1
            if keep:
                rows.append(row.copy())
    except SafetyError as error:
        aborted = str(error)
    return program.outcome(), (np.array(rows) if keep else ticks), aborted


def _centred(x: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(x, np.ones(n) / n, mode="same")


def _surface_error(model: TaskModel, rows: np.ndarray, diff: float, period_s: float) -> dict:
    """RMS of τ_hand − (Diff·y(ang, vel) + I·acc) over moving samples of go and back.

    Velocity and acceleration are differentiated offline from the encoder angle with centred
    11-21 ms averages (no filter lag, which would misplace the Karnopp step of Fig. 4).
    """
    active = (rows[:, 1] == 2) | (rows[:, 1] == 3)
    angle, torque = rows[:, 5], rows[:, 9]
    velocity = _centred(np.gradient(_centred(angle, 11), period_s), 11)
    acc = _centred(np.gradient(velocity, period_s), 21)
    moving = active & (np.abs(velocity) > _MOVING_RAD_S)
    surface = np.array([model.torque_nm(a, v, diff) for a, v in zip(angle, velocity, strict=True)])
    residual = torque - surface - model.inertia_kg_m2 * acc
    rms_torque = float(np.sqrt(np.mean(torque[moving] ** 2)))
    rms = float(np.sqrt(np.mean(residual[moving] ** 2)))
    tracking = float(np.sqrt(np.mean((angle[active] - rows[active, 7]) ** 2)))
    return {"rms_nm": rms, "relative": rms / rms_torque, "tracking_rms_rad": tracking}


def _rendering(driver: AdaptWristDriver, out_dir: Path, seed: int) -> dict:
    results = {}
    for task in ("doorknob", "jar"):
        model, runs = driver.display_model(task), {}
        for k, diff in enumerate(_DIFF_LEVELS):
            outcome, rows, aborted = _run_trial(
                driver,
                task,
                diff,
                seed * 1000 + k,
                keep=True,
                mode="test",
                patient=_HEALTHY,
                learned_state=None,
            )
            err = _surface_error(model, rows, diff, driver.device.control_period_s)
            err.update(rom_rad=outcome.metrics["range_of_motion_rad"], aborted=aborted)
            results[f"{task}_{diff:g}"] = err
            active = (rows[:, 1] == 2) | (rows[:, 1] == 3)
            runs[diff] = rows[active][:, [5, 6, 9]]
        plots.plot_rendering(out_dir / f"{task}_rendering.png", task, model, runs)
    return results


class _Protocol:
    """The §IV protocol's bookkeeping: patient state, eq. 15 difficulties, trial records."""

    def __init__(self, driver: AdaptWristDriver, seed: int, progress) -> None:
        self.driver, self.progress = driver, progress
        self.rng = np.random.default_rng([seed, 15])
        self.learned: dict = {}
        self.difficulty = dict.fromkeys(PROTOCOL_TASKS, 1.0)
        self.trials: list[dict] = []
        self.ticks, self.cpu_s = 0, 0.0

    def block(self, name: str, counts: dict[str, int], *, test: bool) -> dict[str, int]:
        """Run one block in random order; return the failures per task."""
        order = [task for task, n in counts.items() for _ in range(n)]
        failures = dict.fromkeys(PROTOCOL_TASKS, 0)
        for task in self.rng.permutation(order).tolist():
            diff = 1.0 if test else self.difficulty[task]
            start = time.process_time()
            outcome, ticks, aborted = _run_trial(
                self.driver,
                task,
                diff,
                int(self.rng.integers(2**31)),
                keep=False,
                mode="test" if test else "practice",
                patient={},
                learned_state=self.learned,
            )
            self.cpu_s += time.process_time() - start
            self.ticks += ticks
            m = outcome.metrics
            failures[task] += int(not outcome.success)
            # As the clinic does (gym_core.history, scheduler.adaptive): an aborted trial (a
            # safety stop or a failed tool change) moves neither the learned state nor eq. 15.
            if not aborted:
                self.learned = outcome.learned_state
                if not test:
                    self.difficulty[task] = update_difficulty(diff, m["performance"], _SPECS[task])
            self.trials.append(
                {
                    "block": name,
                    "task": task,
                    "difficulty": diff,
                    "success": outcome.success,
                    "performance": m["performance"],
                    "tool_change_failed": m["tool_change_failed"],
                    "aborted": aborted,
                }
            )
            self.progress(len(self.trials) / 240.0)
        return failures


def _protocol(driver: AdaptWristDriver, seed: int, progress) -> tuple[dict, _Protocol]:
    run = _Protocol(driver, seed, progress)
    even = dict.fromkeys(PROTOCOL_TASKS, 30)
    tests = dict.fromkeys(PROTOCOL_TASKS, 10)
    run.block("session1", even, test=False)
    session1_difficulty = dict(run.difficulty)
    post = run.block("posttest", tests, test=True)
    pre = run.block("pretest", tests, test=True)
    allocation = allocate_trials(pre, post, 90)  # eq. 14
    run.block("session2", allocation, test=False)
    return {
        "post": post,
        "pre": pre,
        "allocation": allocation,
        "session1_final_difficulty": session1_difficulty,
    }, run


def _rfwr_cost_us(model: TaskModel, repeats: int = 20000) -> dict:
    dep, x = np.array([-1.2]), karnopp_features(-1.2, 0.4, model.band_rad_s)
    # The first calls load the compiled code (`devices.jit`): time the calls after them.
    model.fields.predict(dep, x), model.desired_step(-1.2, 0.4, -0.9, 0.001)
    start = time.process_time()
    for _ in range(repeats):
        model.fields.predict(dep, x)
    predict = (time.process_time() - start) / repeats * 1e6
    start = time.process_time()
    for _ in range(repeats):
        model.desired_step(-1.2, 0.4, -0.9, 0.001)
    return {"predict_us": predict, "desired_step_us": (time.process_time() - start) / repeats * 1e6}


def _metric(value, paper, note: str) -> dict:
    return {"value": value, "paper": paper, "note": note}


def _sweep_metric(sweep: dict, paper: int) -> dict:
    fields, errors = np.array(sweep["fields"]), np.array(sweep["heldout_rms_nm"])
    reach = np.flatnonzero(fields >= paper)
    at_paper = (
        f"the paper's {paper} fields are first reached at init_D = "
        f"{sweep['init_d_per_rad2'][reach[0]]:.0f} rad⁻² ({fields[reach[0]]} fields, held-out "
        f"{errors[reach[0]]:.4f} N·m)"
        if reach.size
        else f"the paper's {paper} fields are not reached in the sweep"
    )
    return _metric(
        sweep,
        paper,
        f"init_D (unstated in seed 000) scaled x{_INIT_D_FACTORS[0]:g}-x{_INIT_D_FACTORS[-1]:g} "
        f"around the shipped value, same recording and shuffles: {fields.min()}-{fields.max()} "
        f"fields, held-out RMS {errors.min():.4f}-{errors.max():.4f} N·m; {at_paper}. The "
        "count follows init_D; the accuracy hardly does (init_d_sweep.png)",
    )


def _model_metrics(models: LearnedModels, trained: dict, sweeps: dict[str, dict]) -> dict:
    out = {}
    for task, paper in (*_PAPER_FIELDS.items(), ("faucet", None)):
        model, rec, _ = trained[task]
        out[f"{task}_receptive_fields"] = _metric(
            model.fields.n_fields, paper, "RFWR fields after training (Fig. 6b / 7b)"
        )
        if task in sweeps:
            out[f"{task}_receptive_fields_vs_init_d"] = _sweep_metric(sweeps[task], paper)
        out[f"{task}_heldout_rms_nm"] = _metric(
            models.heldout_rms_nm[task], None, "held-out cycles; the paper says 'fits very well'"
        )
        out[f"{task}_heldout_floor_rms_nm"] = _metric(
            truth_heldout_rms_nm(task, rec), None, "the real tool's own sliding model, same data"
        )
        real = REAL_TOOLS[task].inertia_kg_m2
        out[f"{task}_inertia_kg_m2"] = _metric(
            model.inertia_kg_m2,
            None,
            f"I_tool of eq. 3, one global least-squares fit of τ on [acc, x̃]; the real tool's "
            f"is {real:g} kg·m² ({100.0 * (model.inertia_kg_m2 / real - 1.0):+.0f} %). The "
            "global fit cannot follow the angle-dependent β, and what it misses leaks into acc: "
            "refitting Î on τ − RFWR(x) and RFWR on τ − Î·acc in turn moves the doorknob's from "
            "0.70 to 1.49 g·m² in four rounds (measured 2026-12-17; not shipped, a slow "
            "alternation). Eq. 7 renders with max(Î, display_inertia_floor_kg_m2)",
        )
    for task, (angle, _) in _SLICES.items():
        model, edge = models.tasks[task], 2.0 * models.tasks[task].band_rad_s
        up, down = model.torque_nm(angle, edge), model.torque_nm(angle, -edge)
        out[f"{task}_karnopp_jump_nm"] = _metric(
            up - down,
            "> 0",
            f"y(+v) − y(−v) at {angle} rad just outside the zero band: the friction step of "
            "Fig. 4 (doorknob: turning, towards −, needs more torque than releasing)",
        )
    return out


def _rendering_metrics(render: dict) -> dict:
    out = {}
    for key, err in render.items():
        out[f"render_{key}_surface_rms_nm"] = _metric(
            err["rms_nm"], None, f"τ_hand − Diff·y − I·acc over |vel| > {_MOVING_RAD_S} rad/s"
        )
        out[f"render_{key}_surface_relative"] = _metric(
            err["relative"], None, "the surface RMS over the RMS hand torque ('closely follows')"
        )
        out[f"render_{key}_tracking_rms_rad"] = _metric(
            err["tracking_rms_rad"], None, "encoder angle − virtual-tool angle (eq. 12 PD)"
        )
    out["render_doorknob_rom_by_diff_rad"] = _metric(
        [render[f"doorknob_{d:g}"]["rom_rad"] for d in _DIFF_LEVELS],
        "decreasing",
        f"range of motion at Diff {_DIFF_LEVELS} with the same healthy hand",
    )
    out["render_safety_aborts"] = _metric(
        sum(bool(e["aborted"]) for e in render.values()), 0, "rendering trials stopped by safety"
    )
    return out


def _protocol_metrics(result: dict, run: _Protocol, period_s: float) -> dict:
    products = {t: result["pre"][t] * result["post"][t] for t in PROTOCOL_TASKS}
    tied = [t for t in PROTOCOL_TASKS if list(products.values()).count(products[t]) > 1]
    allocation_note = "eq. 14 allocation" + (
        f"; {' and '.join(tied)} tie on PE_pre · PE_post, so their last trial goes by eq. 14's "
        "tie-break (the task listed first), not by the data"
        if tied
        else ""
    )
    sim_s = run.ticks * period_s
    return {
        "session2_trials": _metric(
            result["allocation"], {"jar": 56, "doorknob": 25, "doorbell": 9}, allocation_note
        ),
        "test_error_products": _metric(
            products, {"jar": 56, "doorknob": 25, "doorbell": 9}, "PE_pre · PE_post per task"
        ),
        "posttest_failures": _metric(result["post"], None, "out of 10 at Diff = 1"),
        "pretest_failures": _metric(result["pre"], None, "out of 10 at Diff = 1"),
        "session1_final_difficulty": _metric(
            result["session1_final_difficulty"], None, "eq. 15 after 30 trials (Fig. 10c-e)"
        ),
        "tool_change_failures": _metric(
            int(sum(t["tool_change_failed"] for t in run.trials)),
            0,
            "over all trials (each one aborts its trial)",
        ),
        "safety_aborts": _metric(
            sum(bool(t["aborted"]) and not t["tool_change_failed"] for t in run.trials),
            0,
            "trials stopped by surveillance",
        ),
        "practice_trials": _metric(
            sum(t["block"].startswith("session") for t in run.trials), 180, "plus 60 tests"
        ),
        "station_us_per_tick": _metric(
            run.cpu_s / max(run.ticks, 1) * 1e6, None, "CPU per control period, whole trial"
        ),
        "real_time_factor": _metric(
            sim_s / max(run.cpu_s, 1e-9), None, "simulated s per CPU s in fast mode"
        ),
    }


def run_adapt_experiment(
    out_dir: Path, *, seed: int = 0, progress: Callable[[str, float], None] | None = None
) -> dict:
    """Train, render and run the §IV protocol; write report.json and the figures."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report_progress = progress or (lambda _stage, _fraction: None)
    report_progress("training task models", 0.0)
    models, trained = _models(seed)
    for task, (model, rec, _) in trained.items():
        plots.plot_task_model(out_dir / f"{task}_receptive_fields.png", task, model, rec)
    for task, (angle, half) in _SLICES.items():
        model, rec, _ = trained[task]
        plots.plot_velocity_slice(
            out_dir / f"{task}_velocity_slice.png", task, model, rec, angle, half
        )
    sweeps = {
        task: init_d_sweep(task, _INIT_D_FACTORS, seed, shipped=trained[task][0])
        for task in _PAPER_FIELDS
    }
    shipped = {task: TRAINING[task].init_d_per_rad2 for task in _PAPER_FIELDS}
    plots.plot_init_d_sweep(out_dir / "init_d_sweep.png", sweeps, _PAPER_FIELDS, shipped)
    report_progress("rendering", 0.1)
    driver = _fast_driver(models)
    render = _rendering(driver, out_dir, seed)
    report_progress("protocol", 0.15)
    result, run = _protocol(
        _fast_driver(models), seed, lambda f: report_progress("protocol", 0.15 + 0.8 * f)
    )
    plots.plot_protocol(out_dir / "protocol_schedule.png", run.trials, PROTOCOL_TASKS)
    metrics = {
        **_model_metrics(models, trained, sweeps),
        **_rendering_metrics(render),
        **_protocol_metrics(result, run, driver.device.control_period_s),
    }
    cost = _rfwr_cost_us(models.tasks["doorknob"])
    metrics["rfwr_predict_us"] = _metric(cost["predict_us"], None, "one eq. 1 prediction")
    metrics["eq7_step_us"] = _metric(cost["desired_step_us"], None, "one eq. 7 step (eq. 6)")
    for name, entry in metrics.items():
        entry.update(provenance(name))
    report = {"experiment": "adapt", "seed": seed, "parameters": _parameters(), "metrics": metrics}
    report = json.loads(json.dumps(report))
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    (out_dir / "trials.json").write_text(json.dumps(run.trials))
    report_progress("done", 1.0)
    return report
