"""Clinic and plan files: defaults, and errors that name the bad field."""

from __future__ import annotations

from pathlib import Path

import pytest

from gym_core.config import load_config
from gym_core.errors import ConfigError
from gym_core.plans import load_plan


def _write(tmp_path: Path, text: str, name: str = "clinic.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_defaults_are_loopback_without_scouting_and_paths_are_relative_to_the_file(tmp_path):
    clinic = load_config(
        _write(tmp_path, 'name = "c"\n[[stations]]\nid = "td1"\ndevice = "theradrive"\n')
    )
    assert clinic.bus.multicast_scouting is False
    assert all("127.0.0.1" in e for e in clinic.bus.router_listen + clinic.bus.connect)
    assert clinic.data_dir == (tmp_path / "rehab-data").resolve()
    assert clinic.history_path == clinic.data_dir / "history.sqlite"
    assert clinic.station("td1").clock == "fast"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[[stations]]\nid = "td1"\ndevice = "toaster"\n', "stations.0.device"),
        ('[[stations]]\nid = "td 1"\ndevice = "theradrive"\n', "stations.0.id"),
        ('[bus]\nconnect = ["127.0.0.1"]\n', "bus.connect.0"),
        ("[bus]\nlease_ms = 5\n", "bus.lease_ms"),
        ('colour = "blue"\n', "colour"),
        ('[[stations]]\nid = "a"\ndevice = "theradrive"\nclock = "slow"\n', "stations.0.clock"),
        (
            '[[stations]]\nid = "a"\ndevice = "theradrive"\n[[stations]]\nid = "a"\n'
            'device = "theradrive"\n',
            "repeated",
        ),
    ],
)
def test_a_bad_field_is_named(tmp_path, text, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config(_write(tmp_path, text))


def test_missing_and_malformed_files_say_so(tmp_path):
    with pytest.raises(ConfigError, match="no such clinic file"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "name = \n"))


def test_unknown_station_lists_the_configured_ones(tmp_path):
    clinic = load_config(_write(tmp_path, '[[stations]]\nid = "td1"\ndevice = "theradrive"\n'))
    with pytest.raises(ConfigError, match=r"configured: \['td1'\]"):
        clinic.station("td9")


def test_plan_file_errors_name_the_field(tmp_path):
    good = (
        'session_id = "s1"\npatient_id = "p1"\nstation_id = "td1"\ntask = "tracking"\n'
        'mode = "position_adaptive"\ntrials = 3\ntrial_duration_s = 30\n'
    )
    assert load_plan(_write(tmp_path, good, "plan.toml")).trials == 3
    with pytest.raises(ConfigError, match="trials: Input should be greater than or equal to 1"):
        load_plan(_write(tmp_path, good.replace("trials = 3", "trials = 0"), "plan.toml"))
    with pytest.raises(ConfigError, match="trial_duration_s: Field required"):
        load_plan(_write(tmp_path, good.replace("trial_duration_s = 30\n", ""), "plan.toml"))
