"""Text RPC ports, as YARP's ``rpc`` ports: a command line in, one reply line out.

Replies start with ``ok`` or ``fail <reason>`` by convention. The server answers on its own thread
(never on a Zenoh thread), one request at a time, so handlers may take seconds. A client calling a port
that no process serves gets :class:`RpcError` at once (no hang); a server that does not answer within
the timeout gives :class:`RpcError` after it.
"""
from __future__ import annotations

import json
import logging
import queue
import threading
import time
from typing import Callable

import zenoh

from r1det.bus import names

log = logging.getLogger(__name__)


class RpcError(RuntimeError):
    """No reply: the port does not exist, or the server did not answer in time."""


class RpcServer:
    """Serves text commands on ``r1det/<ns>/rpc/<name>`` with ``handler(line) -> reply``."""

    kind = "rpc"

    def __init__(self, node, name: str, handler: Callable[[str], str]) -> None:
        self.node = node
        self.name = names.validate_port_name(name)
        self.handler = handler
        self.served = 0
        self._queries: "queue.Queue[zenoh.Query | None]" = queue.Queue()
        self._queryable = node.session.declare_queryable(names.rpc_key(node.namespace, self.name), self._queries.put)
        self._token = node.declare_token("rpc", "Bottle", self.name)
        self._admin = node.session.declare_queryable(names.admin_key(node.namespace, self.name), self._on_admin)
        self._thread = threading.Thread(target=self._serve, name=f"rpc{name}", daemon=True)
        self._closed = False
        self._thread.start()

    def _serve(self) -> None:
        while True:
            query = self._queries.get()
            if query is None:
                return
            try:
                line = query.payload.to_string() if query.payload is not None else ""
                try:
                    reply = self.handler(line)
                except Exception as e:  # a handler bug becomes a fail reply, not a dead port
                    log.exception("%s: handler failed on %r", self.name, line)
                    reply = f"fail internal error: {type(e).__name__}: {e}"
                query.reply(query.key_expr, str(reply))
                self.served += 1
            except Exception:
                log.exception("%s: could not reply", self.name)
            finally:
                query.drop()

    def _on_admin(self, query: zenoh.Query) -> None:
        info = {"ok": True, "name": self.name, "kind": "rpc", "type": "Bottle", "module": self.node.module,
                "served": self.served, "queued": self._queries.qsize()}
        query.reply(query.key_expr, json.dumps(info))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._admin.undeclare()
        self._queryable.undeclare()
        self._token.undeclare()
        self._queries.put(None)
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)


class RpcClient:
    """Sends text commands to an RPC port and returns the reply line."""

    def __init__(self, node, name: str, timeout: float = 10.0) -> None:
        self.node = node
        self.name = names.validate_port_name(name)
        self.timeout = timeout
        self._key = names.rpc_key(node.namespace, self.name)

    def call(self, line: str, timeout: float | None = None) -> str:
        """Send ``line``; return the reply. Raises RpcError if there is no server or no reply."""
        timeout = self.timeout if timeout is None else timeout
        t0 = time.monotonic()
        replies = self.node.session.get(self._key, payload=line, timeout=timeout)
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_string()
            raise RpcError(f"{self.name}: error reply {reply.err.payload.to_string()!r}")
        if time.monotonic() - t0 < 0.8 * timeout:
            raise RpcError(f"no RPC port {self.name} on the bus (namespace {self.node.namespace!r}); "
                           "see `r1det name list`")
        raise RpcError(f"{self.name} did not reply within {timeout:g} s")
