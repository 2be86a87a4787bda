"""``r1det server``: a Zenoh session in router mode, the equivalent of ``yarp server``.

No ``zenohd`` binary can be installed here, and zenoh-python can open a router session itself
(rmw_zenoh does the same), so the router is this small process.
"""
from __future__ import annotations

import signal
import threading

import zenoh

from r1det.bus.config import BusConfig


def run_router(config: BusConfig, ready: threading.Event | None = None, stop: threading.Event | None = None) -> None:
    """Serve as the bus router until SIGINT/SIGTERM (or ``stop`` is set)."""
    if config.mode != "router":
        config = config.replace(mode="router")
    config = config.replace(connect=())
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(config.to_zenoh())
    try:
        if ready is not None:
            ready.set()
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
