"""Key expressions of the clinic bus, all under `rehab/<clinic>/` (DESIGN.md §1).

Build keys only through these functions so that a typo is a `NameError`, not a silent
subscription to nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ClinicKeys"]


@dataclass(frozen=True)
class ClinicKeys:
    """Key-expression builder for one clinic."""

    clinic: str

    @property
    def root(self) -> str:
        """Prefix of every key of this clinic."""
        return f"rehab/{self.clinic}"

    def station(self, station_id: str, topic: str) -> str:
        """`status`, `telemetry`, `trial`, `event`, `cmd` or `ack` of one station ("*" for all)."""
        if topic not in _STATION_TOPICS:
            raise ValueError(
                f"station topic must be one of {sorted(_STATION_TOPICS)}, got {topic!r}"
            )
        return f"{self.root}/station/{station_id}/{topic}"

    def patient(self, patient_id: str, topic: str) -> str:
        """`history` or `schedule` of one patient ("*" for all)."""
        if topic not in _PATIENT_TOPICS:
            raise ValueError(
                f"patient topic must be one of {sorted(_PATIENT_TOPICS)}, got {topic!r}"
            )
        return f"{self.root}/patient/{patient_id}/{topic}"

    @property
    def estop(self) -> str:
        """Emergency stop, heard by every station."""
        return f"{self.root}/safety/estop"

    @property
    def sessions(self) -> str:
        """Scheduler queryable that takes session requests."""
        return f"{self.root}/scheduler/sessions"

    @property
    def session_events(self) -> str:
        """Scheduler publications of session progress."""
        return f"{self.root}/scheduler/events"

    def alive(self, role: str, ident: str) -> str:
        """Liveliness token of one process ("*" for a wildcard)."""
        return f"{self.root}/alive/{role}/{ident}"

    @staticmethod
    def last_chunk(key: str) -> str:
        """The final `/`-separated chunk of a key, e.g. the id in a liveliness key."""
        return str(key).rsplit("/", 1)[-1]

    @staticmethod
    def chunk(key: str, index: int) -> str:
        """One `/`-separated chunk of a key."""
        return str(key).split("/")[index]


_STATION_TOPICS = frozenset({"status", "telemetry", "trial", "event", "cmd", "ack"})
_PATIENT_TOPICS = frozenset({"history", "schedule"})
