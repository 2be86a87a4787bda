"""Module runtime, like YARP's RFModule: configure, ``update()`` at a period, ``respond()`` on RPC.

A module is one process. Subclass :class:`Module`, give it a frozen config dataclass (subclass of
:class:`ModuleConfig`), open ports in :meth:`Module.configure`, do periodic work in :meth:`Module.update`
and answer commands in :meth:`Module.respond`. The runtime adds ``help``, ``status`` and ``quit``, turns
an unknown command into ``fail unknown command '<x>'; ...``, and stops cleanly on SIGINT, SIGTERM or
``quit``: every port and the Zenoh session are closed and the process exits within 2 s.

``update()`` and ``respond()`` never run at the same time (one lock), so module state needs no
further locking; keep both short (long work goes to a worker thread).
"""
from __future__ import annotations

import json
import logging
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any, ClassVar

from r1det.bus import Node, bottle
from r1det.bus.bottle import BottleSyntaxError
from r1det.bus.config import BusConfig
from r1det.config import config_to_dict

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ModuleConfig:
    """Settings every module has.

    Attributes:
        name: instance name (shown by ``r1det name list``; two cameras need two names).
        period: seconds between two ``update()`` calls.
        rpc: name of the module's RPC port (``""``: ``/<name>/rpc``).
    """

    name: str = ""
    period: float = 0.05
    rpc: str = ""

    def __post_init__(self) -> None:
        # cooperative: a module config that also extends a library config (see r1det.config.library_config)
        # runs that config's checks too
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:
            parent()
        if self.period <= 0:
            raise ValueError(f"period must be positive, got {self.period}")


class Module:
    """Base of every r1det process. Subclasses set ``kind``, ``Config`` and ``COMMANDS``."""

    kind: ClassVar[str] = "module"
    Config: ClassVar[type[ModuleConfig]] = ModuleConfig
    #: command syntax → one-line help; the first word of each key is what ``respond`` accepts.
    COMMANDS: ClassVar[dict[str, str]] = {}

    def __init__(self, config: ModuleConfig, node: Node) -> None:
        self.config = config
        self.node = node
        self.stop_event = threading.Event()
        self.started = time.time()
        self.updates = 0

    # ---------------------------------------------------------------- to override
    def configure(self) -> None:
        """Open ports and resources."""

    def update(self) -> None:
        """Periodic work, every ``config.period`` seconds."""

    def respond(self, words: list[Any]) -> str | None:
        """Answer a command (tokenised); return None for a command this module does not know."""
        return None

    def status(self) -> dict[str, Any]:
        """Module-specific status fields (the runtime adds ports and counters)."""
        return {}

    def close(self) -> None:
        """Release resources (ports are closed by the runtime)."""

    # ---------------------------------------------------------------- built-ins
    @property
    def name(self) -> str:
        return self.config.name or self.kind

    @property
    def rpc_name(self) -> str:
        return self.config.rpc or f"/{self.name}/rpc"

    def all_commands(self) -> dict[str, str]:
        return {
            "help": "list the commands with one line each",
            "status": "state, settings and port counters (JSON)",
            "quit": "stop this module cleanly",
            **self.COMMANDS,
        }

    def port_stats(self) -> dict[str, dict[str, Any]]:
        from r1det.bus.ports import InPort, OutPort

        out = {}
        for obj in list(self.node._closables):
            if isinstance(obj, (InPort, OutPort)):
                info = obj.info()
                out[obj.name] = {k: info[k] for k in ("kind", "received", "dropped_bad", "overwritten", "last_error")}
                if "connections" in info:
                    out[obj.name]["connections"] = info["connections"]
        return out

    def full_status(self) -> dict[str, Any]:
        return {
            "module": self.kind,
            "name": self.name,
            "uptime_s": round(time.time() - self.started, 3),
            "updates": self.updates,
            "config": config_to_dict(self.config),
            **self.status(),
            "ports": self.port_stats(),
            "dropped_bad": sum(p["dropped_bad"] for p in self.port_stats().values()),
        }

    def handle_line(self, line: str) -> str:
        """Dispatch one RPC line: built-ins first, then :meth:`respond`."""
        try:
            words = bottle.parse(line)
        except BottleSyntaxError as e:
            return f"fail {e}"
        if not words:
            return "fail empty command; try help"
        cmd = words[0]
        if cmd == "help":
            width = max(len(k) for k in self.all_commands())
            return "ok commands:\n" + "\n".join(f"  {k:<{width}}  {v}" for k, v in self.all_commands().items())
        if cmd == "status":
            return "ok " + json.dumps(self.full_status(), default=str)
        if cmd == "quit":
            self.stop_event.set()
            return "ok bye"
        reply = self.respond(words)
        if reply is None:
            accepted = ", ".join(dict.fromkeys(k.split()[0] for k in self.all_commands()))
            return f"fail unknown command '{bottle.format_bottle(words)}'; accepted: {accepted}; try help"
        return reply


def run_module(cls: type[Module], config: ModuleConfig, bus: BusConfig | None = None,
               install_signals: bool = True) -> int:
    """Run a module until it is told to stop. Returns the process exit code."""
    stop = threading.Event()
    if install_signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    node = Node(config.name or cls.kind, bus)
    module = cls(config, node)
    module.stop_event = stop
    lock = threading.RLock()

    def handle(line: str) -> str:
        with lock:
            return module.handle_line(line)

    try:
        module.configure()
    except (ValueError, FileNotFoundError) as e:
        log.error("%s: cannot start: %s", module.name, e)
        node.close()
        return 2
    except BaseException:
        node.close()
        raise
    code = 0
    try:
        node.rpc_server(module.rpc_name, handle)  # last: a live RPC port means "configured"
        log.info("%s ready (rpc %s)", module.name, module.rpc_name)
        next_t = time.monotonic()
        while not stop.is_set():
            with lock:
                module.update()
                module.updates += 1
            next_t += config.period
            delay = next_t - time.monotonic()
            if delay < 0:  # fell behind: do not try to catch up with a burst
                next_t, delay = time.monotonic(), 0.0
            stop.wait(delay)
    except KeyboardInterrupt:
        pass
    except Exception:
        log.exception("%s failed", module.name)
        code = 1
    finally:
        try:
            module.close()
        finally:
            node.close()
    return code
