"""Pair N streams by an integer ``seq``: the idea of ROS ``message_filters``' exact-time synchroniser.

Every message that belongs to a camera frame carries that frame's ``seq`` (an image its own, a blob box,
a ground-truth box or a detection its ``image_seq``, the joints the ``seq`` of the frame they were read
with). A :class:`SeqJoin` keeps what arrived on each of its N streams by seq, and as soon as all N items
of one seq are there it hands them over together (the return value of :meth:`SeqJoin.put` and the
``on_match`` callback) and forgets them.

The rules, those of ``message_filters::sync_policies::ExactTime``, with ``seq`` for the time stamp:

* each stream keeps at most ``capacity`` items waiting for their partners; the oldest (by arrival) is
  evicted to make room;
* each stream's seqs are assumed to grow (one publisher, in order). So once seq ``s`` is paired, what
  waits with a seq below ``s`` can never be paired: it is dropped (*skipped*), and a later item with a
  seq below ``s`` is refused (*too old*), one with seq ``s`` itself too (*duplicate*, its partners are
  gone);
* a second item of a seq still waiting on the same stream replaces the first (*duplicate*);
* an item more than ``restart_gap`` seqs below the last pair means its source restarted and counts again
  from 0: the join forgets everything (*cleared*, and ``restarts`` counts it) and starts afresh.

Nothing is lost silently: each stream counts what it received, paired, and could not pair by reason, in
:meth:`SeqJoin.stats`; ``on_drop`` sees each such item. There is no clock (memory is bounded by counts,
not seconds), and the join is thread-safe: ports call :meth:`SeqJoin.put` from their own threads. The
callbacks run on the thread whose ``put`` caused them, after the join's lock is released (so they may
call the join again); drops are reported before the match of the same ``put``.
"""
from __future__ import annotations

import operator
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

#: why an item was not paired
REASONS = ("evicted", "skipped", "duplicate", "too_old", "cleared")
_COUNTS = ("received", "matched", *REASONS)

MatchCallback = Callable[..., None]                  # on_match(seq, item_0, ..., item_N-1)
DropCallback = Callable[[str, int, Any, str], None]  # on_drop(stream, seq, item, reason)


class SeqJoin:
    """N streams paired by integer ``seq``, with bounded memory and counted losses.

    Args:
        streams: the N >= 2 stream names, e.g. ``("image", "box")``; matches list the items in this order.
        capacity: items kept waiting per stream, one number for all or one per stream (>= 1 each).
        on_match: called as ``on_match(seq, item_0, ..., item_N-1)`` for each complete seq.
        on_drop: called as ``on_drop(stream, seq, item, reason)`` for each item that will never be
            paired, ``reason`` one of :data:`REASONS`.
        restart_gap: an item more than this many seqs below the last pair is taken for a restarted
            source (default: the largest capacity).

    Example::

        join = SeqJoin(("image", "box"), capacity=90)
        join.put("image", 7, frame)        # -> None: no box of frame 7 yet
        join.put("box", 7, box)            # -> (frame, box)
    """

    def __init__(self, streams: Sequence[str], capacity: int | Sequence[int] = 90,
                 on_match: MatchCallback | None = None, on_drop: DropCallback | None = None,
                 restart_gap: int | None = None) -> None:
        self.streams: tuple[str, ...] = tuple(str(s) for s in streams)
        if len(self.streams) < 2 or len(set(self.streams)) != len(self.streams):
            raise ValueError(f"need two or more distinct stream names, got {list(streams)}")
        caps = list(capacity) if isinstance(capacity, Sequence) else [capacity] * len(self.streams)
        if len(caps) != len(self.streams) or any(not isinstance(c, int) or c < 1 for c in caps):
            raise ValueError(f"capacity must be an int >= 1 or one per stream ({len(self.streams)}), got {capacity}")
        self.capacity: dict[str, int] = dict(zip(self.streams, caps))
        self.restart_gap = max(caps) if restart_gap is None else int(restart_gap)
        if self.restart_gap < 1:
            raise ValueError(f"restart_gap must be >= 1, got {restart_gap}")
        self.on_match = on_match
        self.on_drop = on_drop
        self._index = {s: i for i, s in enumerate(self.streams)}
        self._stores: list[OrderedDict[int, Any]] = [OrderedDict() for _ in self.streams]
        self._counts = [dict.fromkeys(_COUNTS, 0) for _ in self.streams]
        self._matched = 0
        self._restarts = 0
        self._last: int | None = None  # seq of the last pair
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ input
    def put(self, stream: str, seq: int, item: Any) -> tuple[Any, ...] | None:
        """Add ``item`` of frame ``seq`` to ``stream``; the N items of ``seq`` (in stream order) if now complete.

        Raises:
            ValueError: unknown stream. TypeError: ``seq`` is not an integer.
        """
        k = self._stream_index(stream)
        seq = operator.index(seq)
        drops: list[tuple[str, int, Any, str]] = []
        match: tuple[Any, ...] | None = None
        with self._lock:
            self._counts[k]["received"] += 1
            if self._last is not None and seq <= self._last:
                if seq < self._last - self.restart_gap:
                    self._restarts += 1
                    self._clear(drops)
                else:
                    self._drop(k, seq, item, "duplicate" if seq == self._last else "too_old", drops)
                    item = _REFUSED
            if item is not _REFUSED:
                store = self._stores[k]
                if seq in store:
                    self._drop(k, seq, store.pop(seq), "duplicate", drops)
                store[seq] = item
                if all(seq in s for s in self._stores):
                    match = self._pair(seq, drops)
                else:
                    while len(store) > self.capacity[stream]:
                        old_seq, old = store.popitem(last=False)
                        self._drop(k, old_seq, old, "evicted", drops)
        self._report(drops, seq, match)
        return match

    def peek(self, stream: str, seq: int) -> Any | None:
        """The item of ``seq`` waiting on ``stream``, or None (it is left there)."""
        k = self._stream_index(stream)
        with self._lock:
            return self._stores[k].get(operator.index(seq))

    def pending(self, stream: str) -> int:
        """Items waiting on ``stream``."""
        k = self._stream_index(stream)
        with self._lock:
            return len(self._stores[k])

    def clear(self) -> None:
        """Forget every waiting item (counted as *cleared*) and the last pair: the join starts afresh."""
        drops: list[tuple[str, int, Any, str]] = []
        with self._lock:
            self._clear(drops)
        self._report(drops, None, None)

    def stats(self) -> dict[str, Any]:
        """Counts: ``matched`` (complete seqs), ``restarts``, ``last_matched`` (seq or None), and per stream
        under ``streams``: ``received``, ``matched``, each of :data:`REASONS` and ``pending`` (waiting now)."""
        with self._lock:
            return {"matched": self._matched, "restarts": self._restarts, "last_matched": self._last,
                    "streams": {s: {**self._counts[k], "pending": len(self._stores[k])}
                                for k, s in enumerate(self.streams)}}

    # ------------------------------------------------------------------ internals (lock held)
    def _stream_index(self, stream: str) -> int:
        try:
            return self._index[stream]
        except KeyError:
            raise ValueError(f"unknown stream {stream!r}; this join has {list(self.streams)}") from None

    def _pair(self, seq: int, drops: list) -> tuple[Any, ...]:
        items = tuple(s.pop(seq) for s in self._stores)
        self._matched += 1
        self._last = seq
        for k, store in enumerate(self._stores):
            self._counts[k]["matched"] += 1
            for old_seq in [q for q in store if q < seq]:
                self._drop(k, old_seq, store.pop(old_seq), "skipped", drops)
        return items

    def _clear(self, drops: list) -> None:
        for k, store in enumerate(self._stores):
            while store:
                old_seq, old = store.popitem(last=False)
                self._drop(k, old_seq, old, "cleared", drops)
        self._last = None

    def _drop(self, k: int, seq: int, item: Any, reason: str, drops: list) -> None:
        self._counts[k][reason] += 1
        if self.on_drop is not None:
            drops.append((self.streams[k], seq, item, reason))

    # ------------------------------------------------------------------ callbacks (lock released)
    def _report(self, drops: list, seq: int | None, match: tuple[Any, ...] | None) -> None:
        if self.on_drop is not None:
            for d in drops:
                self.on_drop(*d)
        if match is not None and self.on_match is not None:
            self.on_match(seq, *match)


_REFUSED = object()  # marks an item refused on arrival
