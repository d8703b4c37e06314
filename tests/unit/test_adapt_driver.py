"""The ADAPT driver's inputs and the per-patient state it hands back (seed 000 §IV)."""

import json
import math

import pytest

from devices.adapt_wrist import identification
from devices.adapt_wrist.driver import AdaptWristDriver
from devices.learners.rfwr import RfwrParams
from gym_core.errors import ConfigError
from tests.factories import adapt_trial


@pytest.fixture(scope="module")
def driver() -> AdaptWristDriver:
    return AdaptWristDriver()


def _run(driver: AdaptWristDriver, *, mode: str, difficulty: float, learned_state):
    driver.device.mounted = "jar"  # no tool change: a shorter trial
    program = adapt_trial(
        driver, "jar", mode=mode, difficulty=difficulty, seed=2, learned_state=learned_state
    )
    while not program.done:
        program.tick()
    return program.outcome()


@pytest.mark.parametrize(
    ("learned_state", "field"),
    [
        ({"trials": []}, "trials"),
        ({"trials": {"jar": math.inf}}, "trials.jar"),
        ({"trials": {"jar": -1}}, "trials.jar"),
        ({"trials": {"jar": 10**400}}, "trials.jar"),
        ({"difficulty": {"jar": None}}, "difficulty.jar"),
        ({"difficulty": {"jar": math.inf}}, "difficulty.jar"),
        ({"difficulty": {"jar": 0.0}}, "difficulty.jar"),
        ({"performance": {"jar": math.nan}}, "performance.jar"),
        ([], "valid dictionary"),
    ],
)
def test_a_bad_learned_state_is_a_config_error_naming_the_field(
    driver, learned_state, field
) -> None:
    with pytest.raises(ConfigError, match=f"learned_state(.|\n)*{field}"):
        adapt_trial(driver, "jar", learned_state=learned_state)


def test_a_test_trial_keeps_the_practice_difficulty(driver) -> None:
    before = {"trials": {"jar": 5}, "difficulty": {"jar": 0.6}, "performance": {"jar": 0.3}}
    after = _run(driver, mode="test", difficulty=1.0, learned_state=before).learned_state
    assert after["difficulty"]["jar"] == 0.6 and after["performance"]["jar"] == 0.3
    assert after["trials"]["jar"] == 6  # a test trial is still practice for the patient
    practice = _run(driver, mode="practice", difficulty=0.7, learned_state=after)
    assert practice.learned_state["difficulty"]["jar"] == 0.7
    assert practice.learned_state["performance"]["jar"] == practice.metrics["performance"]


def test_the_shipped_models_match_the_settings() -> None:
    document = json.loads(identification.MODEL_FILE.read_text())
    assert document["fingerprint"] == identification.fingerprint()


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("_MULTISINE", ((0.9, 0.35), (0.5, 0.9), (0.25, 2.0))),
        ("_F1_RUN_S", 11.0),
        ("_F2_SWEEP", (2.5, 0.25, 1.3)),
        ("_F1_RFWR", RfwrParams(n_features=4, n_dep=1, init_d=(5.0,))),
        ("_F2_RFWR", RfwrParams(n_features=2, n_dep=1, init_d=(3.0,))),
    ],
)
def test_the_fingerprint_covers_the_current_models(monkeypatch, name, value) -> None:
    shipped = identification.fingerprint()
    monkeypatch.setattr(identification, name, value)
    assert identification.fingerprint() != shipped


def test_the_fingerprint_covers_the_mjcf(monkeypatch, tmp_path) -> None:
    shipped = identification.fingerprint()
    edited = tmp_path / "adapt_wrist.xml"
    edited.write_text(identification.MODEL_PATH.read_text().replace("armature", "armature "))
    monkeypatch.setattr(identification, "MODEL_PATH", edited)
    assert identification.fingerprint() != shipped
