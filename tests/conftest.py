"""Shared fixtures (clinic files on free loopback ports, isolated local Zenoh sessions) and the
order the suite runs in."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from gym_core.clinic import write_clinic_file
from gym_core.config import ClinicConfig, load_config

#: The two longest modules (each 5-7 min on a loaded clean-clone run), one per worker at once.
_LONGEST = ("test_fault_matrix.py", "test_seed000.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The two longest modules first, then the paper reproductions, then the rest.

    Two xdist workers take whole modules in collection order (`scripts/test` passes
    `--no-loadscope-reorder`: xdist's own order, by number of tests, put the three-test fault
    matrix near the end), so a long module that starts last sets the suite's wall time:
    longest first keeps the two workers busy to the end.
    """

    def rank(item: pytest.Item) -> int:
        if item.path.name in _LONGEST:
            return 0
        return 1 if item.get_closest_marker("reproduction") is not None else 2

    items.sort(key=rank)  # stable: each module keeps its own order


@pytest.fixture
def clinic_file(tmp_path: Path) -> Path:
    """A clinic file with one Theradrive station, its router on a free 127.0.0.1 port."""
    return write_clinic_file(tmp_path / "clinic", name="test", stations=[("td1", "theradrive")])


@pytest.fixture
def clinic(clinic_file: Path) -> ClinicConfig:
    """The validated clinic of `clinic_file`."""
    return load_config(clinic_file)


@pytest.fixture
def local_session() -> Iterator[zenoh.Session]:
    """A Zenoh peer that talks to nobody but itself: a real bus inside one process."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", "[]")
    with zenoh.open(conf) as session:
        yield session
