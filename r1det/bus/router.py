"""``r1det server``: a Zenoh session in router mode, the equivalent of ``yarp server``.

No ``zenohd`` binary can be installed here, and zenoh-python can open a router session itself
(rmw_zenoh does the same), so the router is this small process.
"""
from __future__ import annotations

import signal
import threading

import zenoh

from r1det.bus.config import BusConfig


def router_config(config: BusConfig) -> BusConfig:
    """``config`` as a router's: mode router, connected to the other routers of ``config.connect`` (federation:
    sessions and subscriptions are routed across them) except its own listen endpoints (a router told to connect
    where it listens would retry a connection to itself every second).

    Raises:
        ValueError: user/password without a users file: Zenoh would then refuse every session connecting to
            this router, since a router checks incoming sessions against its users file.
    """
    if config.user is not None and not config.users_file:
        raise ValueError("a router with a user and password (to join a protected router) also needs users_file, "
                         "the credentials of the sessions it admits; without it every session would be refused")
    own = set(config.listen)
    return config.replace(mode="router", connect=tuple(e for e in config.connect if e not in own))


def run_router(config: BusConfig, ready: threading.Event | None = None, stop: threading.Event | None = None) -> None:
    """Serve as the bus router until SIGINT/SIGTERM (or ``stop`` is set); see :func:`router_config`."""
    config = router_config(config)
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
