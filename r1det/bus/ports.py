"""YARP-style data ports over Zenoh.

An :class:`OutPort` publishes on its own key. An :class:`InPort` listens to the output ports it is
*connected* to (one Zenoh subscriber per connection), like ``yarp connect``. Connections are made at
construction, by :meth:`InPort.connect`, or from another process through the port's admin queryable
(``r1det connect /a:o /b:i``). Delivery is latest-only by default (YARP's BufferedPort with drop-oldest:
a reader always gets the newest message) or FIFO with ``strict=True`` (nothing is dropped; the publisher
uses ``CongestionControl.BLOCK``).

Garbage, a wrong message type, wrong shapes or an oversized payload are dropped when read and counted
in :attr:`InPort.stats`; one warning is logged per port per 10 s, and the process keeps running.
(Payloads are decoded by the reader, not on Zenoh's thread: a latest-only port never spends time on
the frames it skips; a bad payload that a newer message replaces before it is read is counted as
overwritten, like any skipped frame. Oversized payloads are counted on arrival.)
"""
from __future__ import annotations

import collections
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Generic

import zenoh

from r1det.bus import names
from r1det.bus.messages import Annotation, AnnotationRequest, DecodeError, Image, M, Message, decode, encode

if TYPE_CHECKING:  # node.py imports this module
    from r1det.bus.node import Node

log = logging.getLogger(__name__)

# Large messages are fragmented by Zenoh; dropping a fragment under congestion loses the whole
# message, so these types always block instead of dropping.
_BLOCKING_TYPES = (Image, AnnotationRequest, Annotation)


@dataclass
class PortStats:
    """Counters of one port (visible in a module's ``status``)."""

    received: int = 0          # valid messages accepted (input) or written (output)
    dropped_bad: int = 0       # payloads rejected by validation
    overwritten: int = 0       # latest-only: unread messages replaced by a newer one
    after_close: int = 0       # output: writes dropped because the port was already closed (at shutdown)
    last_error: str = ""


class _Port:
    kind = ""

    def __init__(self, node: Node, name: str, msg_type: type[Message]) -> None:
        self.node = node
        self.name = names.validate_port_name(name)
        self.msg_type = msg_type
        self.stats = PortStats()
        self._token = node.declare_token(self.kind, msg_type.TYPE, self.name)
        self._admin = node.session.declare_queryable(names.admin_key(node.namespace, self.name), self._on_admin)
        self._closed = False

    def info(self) -> dict:
        return {"name": self.name, "kind": self.kind, "type": self.msg_type.TYPE,
                "module": self.node.module, **asdict(self.stats)}

    def _admin_command(self, words: list[str]) -> dict:
        if words[:1] in ([], ["info"]):
            return {"ok": True, **self.info()}
        return {"ok": False, "error": f"unknown admin command {' '.join(words)!r}; accepted: info"}

    def _on_admin(self, query: zenoh.Query) -> None:
        try:
            text = query.payload.to_string() if query.payload is not None else ""
            reply = self._admin_command(text.split())
        except Exception as e:  # an admin query must never kill the port
            reply = {"ok": False, "error": f"{type(e).__name__}: {e}"}
        query.reply(query.key_expr, json.dumps(reply))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._admin.undeclare()
        self._token.undeclare()


class OutPort(_Port):
    """Publishes messages of one type on ``r1det/<ns>/port/<name>``."""

    kind = "out"

    def __init__(self, node: Node, name: str, msg_type: type[Message], strict: bool = False) -> None:
        super().__init__(node, name, msg_type)
        self.strict = strict
        blocking = strict or issubclass(msg_type, _BLOCKING_TYPES)
        self._pub = node.session.declare_publisher(
            names.data_key(node.namespace, self.name),
            congestion_control=zenoh.CongestionControl.BLOCK if blocking else zenoh.CongestionControl.DROP,
            express=not issubclass(msg_type, _BLOCKING_TYPES),
        )
        self._seq = 0
        self._lock = threading.Lock()

    def write(self, msg: Message) -> int:
        """Publish ``msg``. A ``seq`` < 0 gets the port's next sequence number and a zero ``stamp``
        the current time. Returns the sequence number sent. After :meth:`close` (a callback thread of the
        module may still be handling a message while the node shuts down) the message is dropped and
        counted in ``after_close``."""
        if not isinstance(msg, self.msg_type):
            raise TypeError(f"port {self.name} carries {self.msg_type.TYPE}, not {type(msg).__name__}")
        with self._lock:
            if self._closed:
                self.stats.after_close += 1
                return msg.seq
            if msg.seq < 0:
                msg.seq = self._seq
            self._seq = max(self._seq, msg.seq) + 1
            if not msg.stamp:
                msg.stamp = time.time()
            self._pub.put(encode(msg))
            self.stats.received += 1
        return msg.seq

    def has_readers(self) -> bool:
        """Whether any input port is connected to this one right now."""
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]  # zenoh's stub says bool

    def info(self) -> dict:
        return {**super().info(), "readers": self.has_readers()}

    def close(self) -> None:
        with self._lock:  # not while a write is putting
            if not self._closed:
                self._pub.undeclare()
            super().close()


class InPort(_Port, Generic[M]):
    """Receives messages of one type from the output ports it is connected to.

    Args:
        strict: FIFO delivery of every message (queue of ``queue_size``; beyond it the oldest are
            dropped and counted as overwritten) instead of latest-only.
        callback: if given, called on a dedicated thread with each valid message (in order),
            instead of buffering for :meth:`read`.
    """

    kind = "in"
    msg_type: type[M]

    def __init__(self, node: Node, name: str, msg_type: type[M], strict: bool = False,
                 queue_size: int = 1024, callback: Callable[[M], None] | None = None) -> None:
        super().__init__(node, name, msg_type)
        self.strict = strict
        # latest-only: a one-slot deque under a condition; strict: a C-level SimpleQueue, whose put/get
        # cost less per message than a Python condition (measurable at thousands of images per second)
        self._buf: collections.deque = collections.deque(maxlen=1)
        self._queue: queue.SimpleQueue[zenoh.Sample | None] = queue.SimpleQueue()
        self._queue_size = queue_size
        self._cond = threading.Condition()
        self._subs: dict[str, zenoh.Subscriber] = {}
        self._last_warning = 0.0
        self._callback = callback
        self._cb_thread: threading.Thread | None = None
        if callback is not None:
            self._cb_thread = threading.Thread(target=self._callback_loop, name=f"cb{name}", daemon=True)
            self._cb_thread.start()

    # ------------------------------------------------------------ connections
    @property
    def connections(self) -> list[str]:
        return sorted(self._subs)

    def connect(self, source: str) -> None:
        """Listen to output port ``source`` (idempotent)."""
        names.validate_port_name(source)
        with self._cond:
            if self._closed:
                raise RuntimeError(f"port {self.name} is closed")
            if source in self._subs:
                return
            self._subs[source] = self.node.session.declare_subscriber(
                names.data_key(self.node.namespace, source), self._on_sample
            )

    def disconnect(self, source: str) -> bool:
        """Stop listening to ``source``; False if it was not connected."""
        with self._cond:
            sub = self._subs.pop(source, None)
        if sub is None:
            return False
        sub.undeclare()
        return True

    def _admin_command(self, words: list[str]) -> dict:
        if len(words) == 2 and words[0] in ("connect", "disconnect"):
            try:
                if words[0] == "connect":
                    self.connect(words[1])
                elif not self.disconnect(words[1]):
                    return {"ok": False, "error": f"{words[1]} is not connected to {self.name}"}
            except ValueError as e:
                return {"ok": False, "error": str(e)}
            return {"ok": True, **self.info()}
        if words[:1] in ([], ["info"]):
            return {"ok": True, **self.info()}
        return {"ok": False, "error": f"unknown admin command {' '.join(words)!r}; "
                                      "accepted: info, connect <port>, disconnect <port>"}

    def info(self) -> dict:
        return {**super().info(), "connections": self.connections, "strict": self.strict}

    # ------------------------------------------------------------ delivery
    def _reject(self, why: str) -> None:
        with self._cond:  # called from the Zenoh thread and from readers
            self.stats.dropped_bad += 1
            self.stats.last_error = why
            now = time.monotonic()
            warn = now - self._last_warning > 10.0
            if warn:
                self._last_warning = now
        if warn:
            log.warning("%s: dropped a bad message (%s); %d dropped so far", self.name, why, self.stats.dropped_bad)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a Zenoh thread: only buffer the sample and wake the reader. Copying and decoding
        # happen in read(), so a latest-only port pays nothing for the frames it never reads. The size
        # check is free (no copy) and done here, so an oversized payload is counted even if a newer
        # message replaces it before it is read.
        limit = self.node.config.max_payload
        if len(sample.payload) > limit:
            self._reject(f"payload of {len(sample.payload)} bytes exceeds the {limit}-byte limit")
            return
        if self.strict:
            if self._queue.qsize() >= self._queue_size:
                try:
                    self._queue.get_nowait()  # full: drop the oldest
                    self.stats.overwritten += 1
                except queue.Empty:
                    pass
            self._queue.put(sample)
            return
        with self._cond:
            if self._buf:
                self.stats.overwritten += 1
            self._buf.append(sample)
            self._cond.notify_all()

    def _decode(self, sample: zenoh.Sample) -> M | None:
        payload = sample.payload
        limit = self.node.config.max_payload
        try:
            msg = decode(payload.to_bytes(), self.msg_type, max_size=limit)
        except DecodeError as e:
            self._reject(str(e))
            return None
        self.stats.received += 1
        return msg

    def read(self, timeout: float | None = None) -> M | None:
        """The next valid message (latest-only: the newest unread one), waiting up to ``timeout``
        seconds (``None``: forever, ``0``: do not wait). Returns None on timeout or when the port
        closes. Invalid payloads met on the way are dropped and counted."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            sample = self._next_strict(deadline) if self.strict else self._next_latest(deadline)
            if sample is None:
                return None
            msg = self._decode(sample)
            if msg is not None:
                return msg

    def _next_latest(self, deadline: float | None) -> zenoh.Sample | None:
        with self._cond:
            while not self._buf:
                if self._closed:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining if remaining is not None else 0.5)
            return self._buf.popleft()

    def _next_strict(self, deadline: float | None) -> zenoh.Sample | None:
        while True:
            if self._closed and self._queue.empty():
                return None
            remaining = 0.5 if deadline is None else deadline - time.monotonic()
            try:
                if remaining <= 0:
                    sample = self._queue.get_nowait()
                else:
                    sample = self._queue.get(timeout=min(remaining, 0.5))
            except queue.Empty:
                if deadline is not None and time.monotonic() >= deadline:
                    return None
                continue
            if sample is not None:  # None: the wake-up sent by close()
                return sample

    def pending(self) -> int:
        with self._cond:
            return self._queue.qsize() if self.strict else len(self._buf)

    def _callback_loop(self) -> None:
        callback = self._callback
        assert callback is not None  # the loop runs only when a callback was given
        while True:
            msg = self.read(timeout=0.2)
            if msg is None:
                if self._closed:  # closed and drained
                    return
                continue
            try:
                callback(msg)
            except Exception:
                log.exception("%s: callback failed", self.name)

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            subs, self._subs = list(self._subs.values()), {}
            super().close()
            self._cond.notify_all()
        self._queue.put(None)  # wakes a strict reader
        for sub in subs:
            sub.undeclare()
        if self._cb_thread is not None and self._cb_thread is not threading.current_thread():
            self._cb_thread.join(timeout=1.0)
