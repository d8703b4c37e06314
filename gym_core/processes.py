"""Entry points of the clinic's long-running processes (router, history service).

Each one opens its own Zenoh session, serves until SIGTERM or SIGINT, and closes cleanly.
The scheduler and station processes follow the same pattern in their own packages.
"""

from __future__ import annotations

import logging
import signal
import threading

from .bus import open_session
from .config import ClinicConfig
from .history import HistoryStore
from .history_service import HistoryService

__all__ = ["configure_logging", "run_history_service", "run_router", "stop_on_signals"]

_ROUTER_WAIT_S = 30.0


def configure_logging(role: str) -> None:
    """One log format for every process: time, role, level, message."""
    logging.basicConfig(
        level=logging.INFO,
        format=f"%(asctime)s {role} %(levelname)s %(name)s: %(message)s",
    )


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT (call from the main thread)."""
    stop = threading.Event()

    def _handler(signum: int, _frame: object) -> None:
        logging.getLogger(__name__).info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)
    return stop


def run_router(clinic: ClinicConfig) -> None:
    """Be the clinic's Zenoh router until signalled."""
    stop = stop_on_signals()
    with open_session(clinic.bus, mode="router"):
        logging.getLogger(__name__).info("router listening on %s", list(clinic.bus.router_listen))
        stop.wait()


def run_history_service(clinic: ClinicConfig) -> None:
    """Serve the patient histories until signalled."""
    stop = stop_on_signals()
    with (
        HistoryStore(clinic.history_path) as store,
        open_session(clinic.bus, wait_s=_ROUTER_WAIT_S, stop=stop) as session,
    ):
        service = HistoryService(clinic, session, store)
        logging.getLogger(__name__).info("history service on %s", clinic.history_path)
        service.serve(stop)
