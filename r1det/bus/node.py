"""A process's presence on the bus: one Zenoh session and the ports declared on it.

``Node`` is what a module (or a command-line tool) opens first::

    with Node("detector") as node:
        dets = node.out_port("/detection/dets:o", Detections)
        images = node.in_port("/detection/img:i", Image, connect=["/r1sim/head/rgbImage:o"])
        msg = images.read(timeout=1.0)

Closing the node undeclares every port and closes the session (a Zenoh session left open keeps the
process from exiting). Sessions are not fork-safe: start other processes with ``subprocess``.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from r1det.bus import names
from r1det.bus.config import BusConfig, load_bus_config
from r1det.bus.messages import M, Message
from r1det.bus.ports import InPort, OutPort
from r1det.bus.rpc import RpcClient, RpcServer

log = logging.getLogger(__name__)


class BusError(RuntimeError):
    """The bus could not be reached or a bus operation failed."""


class Node:
    """One Zenoh session plus the ports, RPC servers and tokens declared through it.

    Args:
        module: name announced with every port (``r1det name list`` shows it).
        config: how to reach the network; ``None`` reads the environment (see :mod:`r1det.bus.config`).
    """

    def __init__(self, module: str, config: BusConfig | None = None) -> None:
        self.module = names.validate_token("module name", module)
        self.config = config or load_bus_config()
        try:
            self.session = zenoh.open(self.config.to_zenoh())
        except zenoh.ZError as e:
            where = ", ".join(self.config.connect) or "(no endpoint)"
            reason = str(e).split(" at /")[0].strip()  # Zenoh appends the Rust source location
            raise BusError(
                f"cannot join the bus at {where}: {reason} Is the router running (`r1det server`)? Or did it refuse "
                "this session's user/password (a router with a users file admits only its users, one without "
                "admits only sessions without)?"
            ) from None
        self._closables: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False
        #: when set (the module runtime sets it to the module's lock), every in-port callback and RPC
        #: handler declared through this node runs holding it, so they never overlap each other
        self.callback_lock: threading.RLock | None = None

    # ------------------------------------------------------------ factories
    def out_port(self, name: str, msg_type: type[Message], strict: bool = False) -> OutPort:
        return self._keep(OutPort(self, name, msg_type, strict=strict))

    def in_port(self, name: str, msg_type: type[M], strict: bool = False,
                connect: list[str] | tuple[str, ...] = (), queue_size: int = 1024,
                callback: Callable[[M], None] | None = None) -> InPort[M]:
        if callback is not None:
            callback = self._serialised(callback)
        port = self._keep(InPort(self, name, msg_type, strict=strict, queue_size=queue_size, callback=callback))
        for src in connect:
            port.connect(src)
        return port

    def rpc_server(self, name: str, handler: Callable[[str], str]) -> RpcServer:
        return self._keep(RpcServer(self, name, self._serialised(handler)))

    def rpc_client(self, name: str, timeout: float = 10.0) -> RpcClient:
        return RpcClient(self, name, timeout=timeout)

    def _serialised(self, fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
        lock = self.callback_lock
        if lock is None:
            return fn

        def locked(arg: Any) -> Any:
            with lock:
                return fn(arg)
        return locked

    # ------------------------------------------------------------ helpers used by ports
    @property
    def namespace(self) -> str:
        return self.config.namespace

    def declare_token(self, kind: str, msg_type: str, port: str) -> zenoh.LivelinessToken:
        return self.session.liveliness().declare_token(
            names.live_key(self.namespace, kind, msg_type, self.module, port)
        )

    def _keep(self, obj: Any) -> Any:
        with self._lock:
            if self._closed:
                obj.close()
                raise BusError("node is closed")
            self._closables.append(obj)
        return obj

    def forget(self, obj: Any) -> None:
        with self._lock:
            if obj in self._closables:
                self._closables.remove(obj)

    # ------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Undeclare every port and close the session. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            objs, self._closables = self._closables[::-1], []
        for obj in objs:
            try:
                obj.close()
            except Exception:  # closing must go on whatever one port did
                log.exception("error while closing %r", obj)
        self.session.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
