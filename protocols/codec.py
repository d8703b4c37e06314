"""The one codec of the bus: JSON for control messages, binary frames for telemetry.

Decoding never raises anything but `ProtocolError`, whose message says what was wrong, so a
receiver can reject, count and carry on (`RejectionCounter`).
"""

from __future__ import annotations

import json
import struct
import threading
from collections import Counter
from typing import TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError

from gym_core.errors import ProtocolError

from .messages import Message

__all__ = [
    "RejectionCounter",
    "TelemetryHeader",
    "decode",
    "decode_one_of",
    "decode_telemetry",
    "encode",
    "encode_telemetry",
]

M = TypeVar("M", bound=Message)

_MAX_PAYLOAD_BYTES = 16 * 1024 * 1024


def encode(message: Message) -> bytes:
    """Serialise a control message to UTF-8 JSON."""
    return message.model_dump_json().encode()


def decode(payload: bytes | bytearray | memoryview, model: type[M]) -> M:
    """Parse and validate a control message of type `model`, or raise `ProtocolError`."""
    raw = bytes(payload)
    if len(raw) > _MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(raw)} bytes exceeds {_MAX_PAYLOAD_BYTES}")
    try:
        return model.model_validate_json(raw)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "<root>"
        raise ProtocolError(
            f"invalid {model.__name__}: {where}: {first['msg']} ({err.error_count()} error(s))"
        ) from None


class TelemetryHeader(BaseModel):
    """Describes one batch of telemetry rows; travels in front of the float32 block."""

    model_config = {"frozen": True, "extra": "forbid"}
    schema_version: int = 1
    station_id: str
    trial_id: str
    seq: int
    t0_s: float
    period_s: float
    channels: tuple[str, ...]


# Frame: magic, u32 header length, JSON header, then rows x channels float32, row-major.
_MAGIC = b"RGT1"
_PREFIX = struct.Struct("<4sI")


def encode_telemetry(header: TelemetryHeader, rows: np.ndarray) -> bytes:
    """Pack a (n_rows, n_channels) block of samples behind its header."""
    if rows.ndim != 2 or rows.shape[1] != len(header.channels):
        raise ValueError(
            f"rows must be (n, {len(header.channels)}) for channels {header.channels}, "
            f"got shape {rows.shape}"
        )
    head = header.model_dump_json().encode()
    body = np.ascontiguousarray(rows, dtype="<f4").tobytes()
    return _PREFIX.pack(_MAGIC, len(head)) + head + body


def decode_telemetry(payload: bytes | bytearray | memoryview) -> tuple[TelemetryHeader, np.ndarray]:
    """Unpack a telemetry frame into its header and a (n_rows, n_channels) float32 array."""
    raw = bytes(payload)
    if len(raw) < _PREFIX.size:
        raise ProtocolError(f"telemetry frame of {len(raw)} bytes is shorter than its prefix")
    magic, head_len = _PREFIX.unpack_from(raw)
    if magic != _MAGIC:
        raise ProtocolError(f"telemetry frame magic is {magic!r}, expected {_MAGIC!r}")
    head_end = _PREFIX.size + head_len
    if head_end > len(raw):
        raise ProtocolError(f"telemetry header length {head_len} runs past the frame")
    try:
        header = TelemetryHeader.model_validate_json(raw[_PREFIX.size : head_end])
    except ValidationError as err:
        raise ProtocolError(f"invalid telemetry header: {err.errors()[0]['msg']}") from None
    if header.schema_version != 1:
        raise ProtocolError(f"telemetry schema_version {header.schema_version}, expected 1")
    body = raw[head_end:]
    width = 4 * len(header.channels)
    if width == 0 or len(body) % width:
        raise ProtocolError(
            f"telemetry body of {len(body)} bytes is not a whole number of "
            f"{len(header.channels)}-channel rows"
        )
    rows = np.frombuffer(body, dtype="<f4").reshape(-1, len(header.channels))
    return header, rows


class RejectionCounter:
    """Thread-safe tally of rejected messages by reason, for status reports."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def reject(self, topic: str, error: Exception) -> None:
        """Count one rejected message on `topic`."""
        with self._lock:
            self._counts[f"{topic}: {error}"[:200]] += 1

    @property
    def total(self) -> int:
        """How many messages were rejected so far."""
        with self._lock:
            return sum(self._counts.values())

    def most_common(self, n: int = 5) -> list[tuple[str, int]]:
        """The `n` most frequent rejection reasons."""
        with self._lock:
            return self._counts.most_common(n)


def decode_one_of(payload: bytes | bytearray | memoryview, models: tuple[type[M], ...]) -> M:
    """Decode a message whose `kind` tag picks one of `models`, or raise `ProtocolError`."""
    raw = bytes(payload)
    by_kind = {m.model_fields["kind"].default: m for m in models}
    try:
        kind = json.loads(raw).get("kind")
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError) as err:
        raise ProtocolError(f"payload is not a JSON object: {err}") from None
    if kind not in by_kind:
        raise ProtocolError(f"message kind {kind!r} is not one of {sorted(by_kind)}")
    return decode(raw, by_kind[kind])
