"""Module runtime, like YARP's RFModule: ports from a table, ``update()`` at a period, ``respond()`` on RPC.

A module is one process. Subclass :class:`Module`, give it a frozen config dataclass (subclass of
:class:`ModuleConfig`), declare its ports in :meth:`Module.ports` (a table built from the config: name,
direction, message type, strict or latest, handler), set up in :meth:`Module.configure`, do periodic work
in :meth:`Module.update` and answer commands in :meth:`Module.respond`. The runtime opens the ports of the
table (as ``self.<attr>``), adds ``help``, ``status``, ``quit``, ``get [<param>]`` and ``set <param> <value>``
(for the config fields named in ``SETTINGS``; checked like ``--set``, see :func:`r1det.config.replace_setting`),
turns an unknown command into ``fail unknown command '<x>'; ...``, and stops cleanly on SIGINT, SIGTERM or
``quit``: every port and the Zenoh session are closed and the process exits within 2 s.

Concurrency: one rule, enforced by the runtime. ``configure``, every port handler, ``update`` and every
RPC command (``respond`` and the built-ins) run holding the module's one lock, so they never overlap and
module state needs no lock of its own. (The lock is the node's ``callback_lock``: a port opened with a
callback on ``self.node`` is serialised too.) Keep them short: long work goes to a :class:`~r1det.worker.Worker`
(:meth:`Module.worker`), which the runtime starts after ``configure`` and stops before ``close``, and which
runs outside the lock.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from r1det.bus import Node, bottle
from r1det.bus.bottle import BottleSyntaxError
from r1det.bus.config import BusConfig
from r1det.config import SettingError, config_to_dict, replace_setting
from r1det.portspec import PortSpec, open_ports
from r1det.worker import Worker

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


_BUILTINS = {
    "help": "list the commands with one line each",
    "status": "state, settings and port counters (JSON)",
    "get [<param>]": "a setting's value (JSON); without <param>: the settings that may change at run time",
    "quit": "stop this module cleanly",
}


class Module:
    """Base of every r1det process. Subclasses set ``kind``, ``Config``, ``COMMANDS``, ``SETTINGS`` and
    :meth:`ports`."""

    kind: ClassVar[str] = "module"
    Config: ClassVar[type[ModuleConfig]] = ModuleConfig
    #: command syntax → one-line help; the first word of each key is what ``respond`` accepts.
    COMMANDS: ClassVar[dict[str, str]] = {}
    #: the config fields ``set <param> <value>`` may change while the module runs (the others need a restart)
    SETTINGS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: ModuleConfig, node: Node) -> None:
        self.config = config
        self.node = node
        self.stop_event = threading.Event()
        self.started = time.time()
        self.updates = 0
        self.workers: dict[str, Worker] = {}

    @classmethod
    def ports(cls, config: Any) -> tuple[PortSpec, ...]:
        """The module's ports for ``config`` (an instance of ``Config``); the runtime opens them before
        :meth:`configure`, the launcher checks manifests and the docs list them from this table."""
        return ()

    # ---------------------------------------------------------------- to override
    def configure(self) -> None:
        """Set up resources; the ports of :meth:`ports` are open already (as ``self.<attr>``)."""

    def update(self) -> None:
        """Periodic work, every ``config.period`` seconds."""

    def respond(self, words: list[Any]) -> str | None:
        """Answer a command (tokenised); return None for a command this module does not know."""
        return None

    def status(self) -> dict[str, Any]:
        """Module-specific status fields (the runtime adds ports, workers and counters)."""
        return {}

    def reconfigure(self, old: Any, new: Any) -> None:
        """Called (under the lock) after ``set`` replaced ``self.config`` (``old``) by ``new``: hand the
        change to the library objects built from the config. Raise ValueError to refuse it (the old
        config is restored)."""

    def close(self) -> None:
        """Release resources (ports are closed by the runtime)."""

    # ---------------------------------------------------------------- runtime services
    def worker(self, step: Callable[[], bool], name: str = "worker", **options: Any) -> Worker:
        """A :class:`~r1det.worker.Worker` calling ``step`` off the lock (``options``: min_interval,
        idle_wait, stop_timeout); started by the runtime after :meth:`configure`, stopped before :meth:`close`."""
        if name in self.workers:
            raise ValueError(f"{self.kind}: a worker named {name!r} exists already")
        self.workers[name] = Worker(f"{self.name}.{name}", step, **options)
        return self.workers[name]

    # ---------------------------------------------------------------- built-ins
    @property
    def name(self) -> str:
        return self.config.name or self.kind

    @property
    def rpc_name(self) -> str:
        return self.config.rpc or f"/{self.name}/rpc"

    def all_commands(self) -> dict[str, str]:
        settable = {"set <param> <value>": "change a setting at run time: " + " ".join(self.SETTINGS)} \
            if self.SETTINGS else {}
        return {**_BUILTINS, **settable, **self.COMMANDS}

    def port_stats(self) -> dict[str, dict[str, Any]]:
        """Per port: ``kind``, ``received``, ``dropped_bad``, ``overwritten``, ``last_error``; an input port also
        ``pending`` (arrived, not read yet) and ``connections``. Every payload that reached an input port is in
        exactly one of ``received``, ``dropped_bad``, ``overwritten`` and ``pending``."""
        from r1det.bus.ports import InPort, OutPort

        out = {}
        for obj in list(self.node._closables):
            if isinstance(obj, (InPort, OutPort)):
                info = obj.info()
                out[obj.name] = {k: info[k] for k in ("kind", "received", "dropped_bad", "overwritten", "last_error")}
                if isinstance(obj, InPort):  # arrived, not yet read: with the counters, every payload is accounted
                    out[obj.name]["pending"] = obj.pending()
                    out[obj.name]["connections"] = info["connections"]
        return out

    def full_status(self) -> dict[str, Any]:
        return {
            "module": self.kind,
            "name": self.name,
            "pid": os.getpid(),
            "started": self.started,  # time.time() at start: a restarted module has a new one
            "uptime_s": round(time.time() - self.started, 3),
            "updates": self.updates,
            "config": config_to_dict(self.config),
            **self.status(),
            **({"workers": {k: w.info() for k, w in self.workers.items()}} if self.workers else {}),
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
        if cmd in ("help", "status", "quit") and len(words) != 1:
            return f"fail usage: {cmd} (no arguments)"
        if cmd == "help":
            width = max(len(k) for k in self.all_commands())
            return "ok commands:\n" + "\n".join(f"  {k:<{width}}  {v}" for k, v in self.all_commands().items())
        if cmd == "status":
            return "ok " + json.dumps(self.full_status(), default=str)
        if cmd == "quit":
            self.stop_event.set()
            return "ok bye"
        if cmd == "get":
            return self._get(words)
        if cmd == "set":
            return self._set(words)
        reply = self.respond(words)
        if reply is None:
            accepted = ", ".join(dict.fromkeys(k.split()[0] for k in self.all_commands()))
            return f"fail unknown command '{bottle.format_bottle(words)}'; accepted: {accepted}; try help"
        return reply

    def _get(self, words: list[Any]) -> str:
        values = config_to_dict(self.config)
        if len(words) == 1:
            return "ok " + json.dumps({k: values[k] for k in self.SETTINGS}, default=str)
        if len(words) != 2 or str(words[1]) not in values:
            return f"fail usage: get [<param>]; parameters: {', '.join(values)}"
        return "ok " + json.dumps(values[str(words[1])], default=str)

    def _set(self, words: list[Any]) -> str:
        if len(words) != 3:
            return "fail usage: set <param> <value>"
        name, old = str(words[1]), self.config
        try:
            new = replace_setting(old, name, words[2], self.SETTINGS)
            self.config = new
            self.reconfigure(old, new)
        except (SettingError, ValueError, TypeError) as e:
            self.config = old
            return f"fail {e}"
        return f"ok {name} = {json.dumps(getattr(new, name), default=str)}"


def run_module(cls: type[Module], config: ModuleConfig, bus: BusConfig | None = None,
               install_signals: bool = True) -> int:
    """Run a module until it is told to stop. Returns the process exit code."""
    stop = threading.Event()
    if install_signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    node = Node(config.name or cls.kind, bus)
    lock = threading.RLock()
    node.callback_lock = lock  # every port handler and RPC command of this node runs holding it
    module = cls(config, node)
    module.stop_event = stop
    try:
        with lock:  # handlers wait until configure is done
            open_ports(module, cls.ports(config))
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
        for worker in module.workers.values():
            worker.start()
        node.rpc_server(module.rpc_name, module.handle_line)  # last: a live RPC port means "configured"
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
            for worker in module.workers.values():
                if not worker.stop():
                    log.warning("%s: worker %s still busy after %g s", module.name, worker.name, worker.stop_timeout)
            with lock:
                module.close()
        finally:
            node.close()
    return code
