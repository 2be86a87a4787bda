"""Text RPC ports, as YARP's ``rpc`` ports: a command line in, one reply line out.

Replies are ``ok``, ``ok <text>`` (``ok <JSON>`` for ``status`` and ``get``) or ``fail <reason>``;
:func:`parse_reply` (or :meth:`RpcClient.request`) splits one into an :class:`RpcReply`. The server answers
on its own thread (never on a Zenoh thread), one request at a time, so handlers may take seconds. A client
calling a port that no process serves gets :class:`RpcError` at once (no hang); a server that does not answer within
the timeout gives :class:`RpcError` after it.
"""
from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from r1det.bus import names

if TYPE_CHECKING:  # node.py imports this module
    from r1det.bus.node import Node

log = logging.getLogger(__name__)


class RpcError(RuntimeError):
    """No reply: the port does not exist, or the server did not answer in time."""


class RpcFailed(RuntimeError):
    """A ``fail <reason>`` reply where an ``ok`` was needed (:meth:`RpcReply.json`, :meth:`RpcClient.ask`)."""


@dataclass(frozen=True)
class RpcReply:
    """One reply line, split: ``ok`` True for ``ok ...``, ``text`` what follows ``ok`` / ``fail``.

    A line that is neither (a peer that breaks the convention) is a failure whose text is the whole line.
    """

    ok: bool
    text: str

    def json(self) -> Any:
        """The JSON value after ``ok`` (``status``, ``get``). Raises :class:`RpcFailed` for a ``fail`` reply,
        ValueError if the text is not JSON."""
        if not self.ok:
            raise RpcFailed(self.text)
        try:
            return json.loads(self.text)
        except json.JSONDecodeError as e:
            raise ValueError(f"reply is not JSON ({e}): {self.text[:80]!r}") from None

    @property
    def line(self) -> str:
        return f"{'ok' if self.ok else 'fail'}{' ' if self.text else ''}{self.text}"


def parse_reply(line: str) -> RpcReply:
    """``"ok 3 objects"`` → ``RpcReply(True, "3 objects")``; ``"fail busy"`` → ``RpcReply(False, "busy")``."""
    for word, ok in (("ok", True), ("fail", False)):
        if line == word or line.startswith(word + " ") or line.startswith(word + "\n"):
            return RpcReply(ok, line[len(word) + 1:])
    return RpcReply(False, line)


class RpcServer:
    """Serves text commands on ``r1det/<ns>/rpc/<name>`` with ``handler(line) -> reply``."""

    kind = "rpc"

    def __init__(self, node: Node, name: str, handler: Callable[[str], str]) -> None:
        self.node = node
        self.name = names.validate_port_name(name)
        self.handler = handler
        self.served = 0
        self._queries: queue.Queue[zenoh.Query | None] = queue.Queue()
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
                # bytes that are not UTF-8 become U+FFFD, so such a line gets its "fail unknown command" reply
                line = query.payload.to_bytes().decode("utf-8", "replace") if query.payload is not None else ""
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

    def __init__(self, node: Node, name: str, timeout: float = 10.0) -> None:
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
            assert reply.err is not None  # a reply is ok or err
            raise RpcError(f"{self.name}: error reply {reply.err.payload.to_string()!r}")
        if time.monotonic() - t0 < 0.8 * timeout:
            raise RpcError(f"no RPC port {self.name} on the bus (namespace {self.node.namespace!r}); "
                           "see `r1det name list`")
        raise RpcError(f"{self.name} did not reply within {timeout:g} s")

    def request(self, line: str, timeout: float | None = None) -> RpcReply:
        """:meth:`call`, with the reply split by :func:`parse_reply`."""
        return parse_reply(self.call(line, timeout))

    def ask(self, line: str, timeout: float | None = None) -> Any:
        """The JSON value of an ``ok <JSON>`` reply (``status``, ``get``); RpcFailed for ``fail``."""
        return self.request(line, timeout).json()
