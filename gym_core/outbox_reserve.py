"""The outbox's disk reserve: room set aside on the station's own disk while it had room, for
what the disk later refuses.

A full disk makes the outbox hold results, safety events and its sequence number in memory
and in the RAM spill (`gym_core.outbox_spill`), which outlive a crash of the station but not a
power cut or a reboot. So the outbox also keeps a reserve file next to it
(`outbox.reserve`, 0600), written whole with zeros when the outbox is first opened: its blocks
are allocated then, so writing into it later takes no new space, however full the disk is.

Each held item is appended to it as one frame and fdatasync'd before the outbox goes on; the
next start takes the frames back (`load`), after a crash or a power cut alike. A frame torn by
the power cut fails its checksum and ends the log, so what was fully written before it is kept.
Once the outbox file holds everything again, `clear` starts a new generation in the header:
older frames no longer count. A header itself torn by a power cut is rebuilt from the frames
(taking them back twice is harmless: the outbox file keeps what it has by id).

Not on copy-on-write filesystems (btrfs, ZFS), where rewriting a block allocates a new one;
there the reserve is as full as the disk and held items are in RAM only, as without it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
import time
from pathlib import Path

from pydantic import ValidationError

from .outbox_spill import SpilledRecord

__all__ = ["DEFAULT_RESERVE_BYTES", "OutboxReserve", "merge_held"]

log = logging.getLogger(__name__)

#: About 500 ADAPT-sized results (about 9 KB each, base64 in a frame) or 2500 Theradrive ones.
DEFAULT_RESERVE_BYTES = 8 << 20

_HEADER = struct.Struct("<8sQ32s")  # magic, generation, sha256 of magic + generation
_HEADER_BYTES = 4096  # one page: the header is rewritten alone
_HEADER_MAGIC = b"RGRESV01"
_FRAME = struct.Struct("<4sQI32s")  # magic, generation, body length, sha256 of the body
_FRAME_MAGIC = b"RGHF"
_CHUNK = 1 << 20


def _boot_id() -> str:
    """This boot's id (Linux), so a frame written before a reboot is known as such."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _header(generation: int) -> bytes:
    head = _HEADER_MAGIC + generation.to_bytes(8, "little")
    return _HEADER.pack(_HEADER_MAGIC, generation, hashlib.sha256(head).digest()).ljust(
        _HEADER_BYTES, b"\0"
    )


class OutboxReserve:
    """The reserve file of one outbox, or none (`path` None, or no room to make one)."""

    def __init__(self, path: Path | None, *, size_bytes: int = DEFAULT_RESERVE_BYTES) -> None:
        self.path = path
        self._fd: int | None = None
        self._generation = 1
        self._end = _HEADER_BYTES
        self._size = size_bytes
        self._full_logged = False
        self._boot = _boot_id()
        self._records: list[tuple[SpilledRecord, str]] = []  # as found by the opening scan
        if path is None:
            return
        try:
            if not path.exists():
                self._make(path, size_bytes)
            self._fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW)
            self._size = os.fstat(self._fd).st_size
            self._records = self._scan()
        except (OSError, struct.error) as err:  # struct.error: shorter than its header
            log.error("outbox reserve %s cannot be used (%s): held items in RAM only", path, err)
            self._close()

    @staticmethod
    def _make(path: Path, size_bytes: int) -> None:
        """Write the whole file (zeros after the header), fsync it, then name it: a reserve
        either exists with all its blocks or not at all."""
        temporary = path.with_name(f".{path.name}.tmp")
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        try:
            os.write(fd, _header(1))
            zeros = bytes(_CHUNK)
            left = size_bytes - _HEADER_BYTES
            while left > 0:
                left -= os.write(fd, zeros[: min(left, _CHUNK)])
            os.fsync(fd)
        except OSError:
            os.close(fd)
            temporary.unlink(missing_ok=True)
            raise
        os.close(fd)
        os.replace(temporary, path)
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)

    def _scan(self) -> list[tuple[SpilledRecord, str]]:
        """The frames of the current generation, in the order they were written: read frame
        by frame up to the first that is not one (an empty reserve reads its header only)."""
        assert self._fd is not None
        magic, generation, digest = _HEADER.unpack(os.pread(self._fd, _HEADER.size, 0))
        head = magic + generation.to_bytes(8, "little")
        header_sound = magic == _HEADER_MAGIC and hashlib.sha256(head).digest() == digest
        offset, found = _HEADER_BYTES, []
        while offset + _FRAME.size <= self._size:
            magic, frame_generation, length, digest = _FRAME.unpack(
                os.pread(self._fd, _FRAME.size, offset)
            )
            if not header_sound and not found and magic == _FRAME_MAGIC:
                generation = frame_generation  # a torn header: the frames say which is current
            if (
                magic != _FRAME_MAGIC
                or frame_generation != generation
                or offset + _FRAME.size + length > self._size
            ):
                break
            body = os.pread(self._fd, length, offset + _FRAME.size)
            if hashlib.sha256(body).digest() != digest:
                break
            try:
                fields = json.loads(body)
                boot = fields.pop("boot", "")
                found.append((SpilledRecord.model_validate(fields), boot))
            except (ValueError, ValidationError) as err:
                log.error("outbox reserve %s: a frame is not a record (%s)", self.path, err)
            offset += _FRAME.size + length
        self._generation, self._end = max(generation, 1), offset
        return found

    def load(self) -> list[tuple[SpilledRecord, str]]:
        """What the reserve held when the outbox was opened: (record, boot id) in filing
        order, the latest version of each item in the place of its first."""
        latest: dict[tuple[str, str], tuple[SpilledRecord, str]] = {}
        for record, boot in self._records:
            latest[(record.table, record.key)] = (record, boot)
        return list(latest.values())

    def hold(
        self, table: str, key: str, payload: bytes = b"", **fields: float | int | bool
    ) -> None:
        """Append one held item and fdatasync it; a refusal is one error line, never a raise."""
        if self._fd is None:
            return
        record = SpilledRecord.from_fields(table, key, payload, order=time.monotonic_ns(), **fields)
        body = json.dumps({**record.model_dump(), "boot": self._boot}).encode()
        frame = _FRAME.pack(
            _FRAME_MAGIC, self._generation, len(body), hashlib.sha256(body).digest()
        )
        if self._end + len(frame) + len(body) > self._size:
            if not self._full_logged:
                log.error(
                    "outbox reserve %s is full (%d bytes): further held items are in RAM only",
                    self.path, self._size,
                )  # fmt: skip
                self._full_logged = True
            return
        try:
            os.pwrite(self._fd, frame + body, self._end)
            os.fdatasync(self._fd)
        except OSError as err:
            log.error("outbox reserve %s refused a write (%s)", self.path, err)
            return
        self._end += len(frame) + len(body)

    def clear(self) -> None:
        """Forget every frame (once the outbox file holds them): a new generation."""
        if self._fd is None or self._end == _HEADER_BYTES:
            return
        try:
            os.pwrite(self._fd, _header(self._generation + 1), 0)
            os.fdatasync(self._fd)
        except OSError as err:
            log.error("outbox reserve %s could not be cleared (%s)", self.path, err)
            return
        self._generation += 1
        self._end = _HEADER_BYTES
        self._records = []
        self._full_logged = False

    def _close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        """Close the file; its frames stay for the next start."""
        self._close()


def merge_held(
    reserved: list[tuple[SpilledRecord, str]], spilled: list[SpilledRecord]
) -> list[SpilledRecord]:
    """What an earlier run held, from its reserve and its RAM spill, in filing order.

    The reserve's frames are in filing order across reboots; the spill's are from this boot
    only (RAM), so for an item in both, the spill's version is the newer if the reserve's was
    written before this boot or earlier on the monotonic clock. Items only in the spill (the
    reserve was full) follow, in their order."""
    boot = _boot_id()
    merged = {(r.table, r.key): r for r, _boot in reserved}
    reserve_boot = {(r.table, r.key): b for r, b in reserved}
    for record in spilled:
        item = (record.table, record.key)
        kept = merged.get(item)
        if kept is None or reserve_boot[item] != boot or record.order > kept.order:
            merged[item] = record
    return list(merged.values())
