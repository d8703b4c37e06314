"""Zenoh session factory: one place that knows the configuration keys.

Open sessions with `with open_session(...) as session:`: Zenoh's callback threads outlive
their handles, and an unclosed session hangs the process at exit (DESIGN.md §6).
"""

from __future__ import annotations

import json
import re
import threading
import time
from typing import Literal

import zenoh

from .config import BusConfig
from .errors import TransportError

__all__ = ["open_session", "zenoh_config"]

Mode = Literal["router", "peer", "client"]


def zenoh_config(bus: BusConfig, *, mode: Mode) -> zenoh.Config:
    """Translate the clinic's bus section into a Zenoh configuration for one process."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bus.multicast_scouting))
    conf.insert_json5("transport/link/tx/lease", json.dumps(bus.lease_ms))
    if mode == "router":
        conf.insert_json5("listen/endpoints", json.dumps(list(bus.router_listen)))
        # A router started by us serves only its listeners; it must not dial anyone.
        conf.insert_json5("connect/endpoints", "[]")
    else:
        conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
        conf.insert_json5("listen/endpoints", "[]")
    return conf


def open_session(
    bus: BusConfig,
    *,
    mode: Mode = "client",
    wait_s: float = 0.0,
    stop: threading.Event | None = None,
) -> zenoh.Session:
    """Open a session on the clinic bus, retrying for up to `wait_s` while the router starts.

    Raises `TransportError` saying where it tried, at once when `stop` is set meanwhile (a
    process signalled before the router came up stops now, not after `wait_s`).
    """
    deadline = time.monotonic() + wait_s
    stop = stop or threading.Event()
    while True:
        try:
            return zenoh.open(zenoh_config(bus, mode=mode))
        except zenoh.ZError as err:
            where = list(bus.router_listen if mode == "router" else bus.connect)
            if time.monotonic() >= deadline:
                # Zenoh appends the Rust source line of the failure: of no use to a coordinator.
                reason = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", str(err))
                hint = "" if mode == "router" else " (is the clinic up? `rehab-gym up` starts it)"
                raise TransportError(
                    f"cannot open a Zenoh {mode} session on {where}{hint}: {reason}"
                ) from None
            if stop.wait(0.05):
                raise TransportError(f"stopped while waiting for the bus on {where}") from None
