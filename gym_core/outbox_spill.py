"""The outbox's spill: what a refusing disk leaves in memory, also in files on a RAM disk.

A station whose disk is full holds its results, safety events and sequence number in memory
(`gym_core.outbox`). A crash of the station would lose them, so each is also written here, one
0600 file per record in a 0700 folder of `/dev/shm` owned by the station's user: RAM, which
outlives the process but not a power cut or a reboot. The next start takes the spill back.

The folder is trusted only if every level of it is a real directory (not a link) owned by this
user and closed to everyone else: another local user could otherwise plant a "result" that the
station would send under its own identity. A folder that fails the check is not used (held
items stay in memory only, one error line). A record that does not validate is renamed
`*.bad` for a person to look at, and the station starts all the same.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import hashlib
import json
import logging
import os
import stat
import time
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

__all__ = ["OutboxSpill", "SpilledRecord"]

log = logging.getLogger(__name__)

_SHM = Path("/dev/shm")


class SpilledRecord(BaseModel):
    """One held item: a result or a safety event (by its id), or the sequence number."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    table: Literal["results", "safety_events", "station_seq"]
    key: str = Field(min_length=1, max_length=256)
    payload_b64: str = ""
    acknowledged: bool = False
    queued_at: float = 0.0
    next_seq: int = Field(0, ge=0)
    #: Filing order within this boot (monotonic, as the spill lives no longer than a boot).
    order: int

    @field_validator("payload_b64")
    @classmethod
    def _strict_base64(cls, value: str) -> str:
        try:
            base64.b64decode(value, validate=True)
        except binascii.Error as err:
            raise ValueError(f"not base64: {err}") from None
        return value

    @property
    def payload(self) -> bytes:
        return base64.b64decode(self.payload_b64)

    @classmethod
    def from_fields(
        cls, table: str, key: str, payload: bytes, *, order: int, **fields: float | int | bool
    ) -> SpilledRecord:
        """The record of one held item (`fields`: queued_at, acknowledged or next_seq)."""
        payload_b64 = base64.b64encode(payload).decode()
        return cls.model_validate(
            {"table": table, "key": key, "payload_b64": payload_b64, **fields, "order": order}
        )


def _owned_and_closed(folder: Path) -> bool:
    try:
        info = os.lstat(folder)
    except OSError:
        return False
    return stat.S_ISDIR(info.st_mode) and info.st_uid == os.geteuid() and info.st_mode & 0o077 == 0


class OutboxSpill:
    """The spill folder of one outbox (None: no spill, held items are in memory only)."""

    def __init__(self, folder: Path | None) -> None:
        self.folder = folder
        self._warned = False

    @classmethod
    def for_outbox(cls, path: Path) -> OutboxSpill:
        """`/dev/shm/rehab-gym-outbox-<uid>/<digest of the outbox's path>`, or no spill
        without /dev/shm."""
        if not _SHM.is_dir():
            return cls(None)
        digest = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:16]
        return cls(_SHM / f"rehab-gym-outbox-{os.geteuid()}" / digest)

    def _levels(self) -> list[Path]:
        assert self.folder is not None
        return [self.folder.parent, self.folder]

    def _usable(self, *, create: bool) -> bool:
        if self.folder is None:
            return False
        for level in self._levels():
            if create and not os.path.lexists(level):
                try:
                    level.mkdir(mode=0o700)
                    os.chmod(level, 0o700)  # whatever the umask
                except FileExistsError:
                    pass
                except OSError as err:
                    self._warn(f"cannot be made ({err})")
                    return False
            if not os.path.lexists(level):
                return False
            if not _owned_and_closed(level):
                self._warn(f"{level} is not a folder of this user closed to others: not used")
                return False
        return True

    def _warn(self, why: str) -> None:
        if not self._warned:
            log.error("outbox spill %s %s; held items are in memory only", self.folder, why)
            self._warned = True

    def hold(
        self, table: str, key: str, payload: bytes = b"", **fields: float | int | bool
    ) -> None:
        """Write (or rewrite) one held record; a refusal is one error line, never a raise."""
        if not self._usable(create=True):
            return
        assert self.folder is not None
        record = SpilledRecord.from_fields(table, key, payload, order=time.monotonic_ns(), **fields)
        name = f"{table}-{hashlib.sha256(key.encode()).hexdigest()[:32]}"
        try:
            temporary = self.folder / f".{name}.tmp"
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
            with os.fdopen(fd, "w") as out:
                out.write(record.model_dump_json())
            os.replace(temporary, self.folder / f"{name}.json")
        except OSError as err:
            self._warn(f"refused a write ({err})")

    def load(self) -> list[SpilledRecord]:
        """Every valid spilled record, in filing order; invalid ones renamed `*.bad`."""
        if not self._usable(create=False):
            return []
        assert self.folder is not None
        records = []
        for file in self.folder.glob("*.json"):
            try:
                record = SpilledRecord.model_validate(json.loads(file.read_text()))
            except (OSError, ValueError, ValidationError) as err:
                log.error("outbox spill %s is not a record (%s): renamed *.bad", file, err)
                file.rename(file.with_suffix(".bad"))
                continue
            records.append(record)
        return sorted(records, key=lambda r: r.order)

    def clear(self) -> None:
        """Remove every record (once the file holds them); the folder goes if it is empty."""
        if not self._usable(create=False):
            return
        assert self.folder is not None
        for file in self.folder.glob("*.json"):
            file.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # kept while a *.bad waits for a person
            self.folder.rmdir()
        self._warned = False
