"""SeqJoin: pairing N streams by seq, bounded memory, every unpaired item counted with its reason."""
from __future__ import annotations

import itertools
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from r1det.bus import SeqJoin
from r1det.bus.seqjoin import REASONS


class Recorder:
    """Collects the join's callbacks."""

    def __init__(self) -> None:
        self.matches: list[tuple] = []
        self.drops: list[tuple[str, int, object, str]] = []

    def match(self, seq, *items) -> None:
        self.matches.append((seq, *items))

    def drop(self, stream, seq, item, reason) -> None:
        self.drops.append((stream, seq, item, reason))


def make(streams=("a", "b"), capacity=10, **kw) -> tuple[SeqJoin, Recorder]:
    rec = Recorder()
    return SeqJoin(streams, capacity, on_match=rec.match, on_drop=rec.drop, **kw), rec


def counts(join: SeqJoin, stream: str) -> dict[str, int]:
    return join.stats()["streams"][stream]


def assert_conserved(join: SeqJoin) -> None:
    """Each item received is paired, dropped for one reason, or still waiting."""
    for name, c in join.stats()["streams"].items():
        assert c["received"] == c["matched"] + sum(c[r] for r in REASONS) + c["pending"], (name, c)


@pytest.mark.parametrize("first", ["a", "b"])
def test_two_streams_pair_in_either_order(first):
    join, rec = make()
    second = "b" if first == "a" else "a"
    assert join.put(first, 7, f"{first}7") is None
    assert join.pending(first) == 1 and join.peek(first, 7) == f"{first}7"
    assert join.put(second, 7, f"{second}7") == ("a7", "b7")  # always in stream order
    assert rec.matches == [(7, "a7", "b7")] and rec.drops == []
    assert join.pending("a") == join.pending("b") == 0 and join.peek("a", 7) is None
    s = join.stats()
    assert s["matched"] == 1 and s["last_matched"] == 7 and s["restarts"] == 0
    assert counts(join, "a")["received"] == counts(join, "a")["matched"] == 1


@pytest.mark.parametrize("order", list(itertools.permutations("abc")))
def test_three_streams_pair_only_when_all_three_are_there(order):
    join, rec = make(("a", "b", "c"))
    results = [join.put(s, 3, s.upper()) for s in order]
    assert results[:2] == [None, None] and results[2] == ("A", "B", "C")
    assert rec.matches == [(3, "A", "B", "C")]
    join.put("a", 4, "x")
    join.put("b", 4, "y")  # c never comes
    assert rec.matches == [(3, "A", "B", "C")] and join.pending("a") == join.pending("b") == 1
    assert_conserved(join)


def test_items_of_other_seqs_never_pair():
    join, rec = make()
    for seq in (1, 2, 3):
        assert join.put("a", seq, seq) is None
    assert join.put("b", 5, 5) is None and join.put("b", 4, 4) is None
    assert rec.matches == [] and join.stats()["matched"] == 0
    assert join.pending("a") == 3 and join.pending("b") == 2


def test_a_full_stream_evicts_its_oldest_item_and_counts_it():
    join, rec = make(capacity=(3, 5))
    for seq in range(5):
        join.put("a", seq, f"a{seq}")
    assert join.pending("a") == 3 and join.peek("a", 1) is None and join.peek("a", 2) == "a2"
    assert counts(join, "a")["evicted"] == 2
    assert rec.drops == [("a", 0, "a0", "evicted"), ("a", 1, "a1", "evicted")]
    assert join.put("b", 1, "b1") is None  # its partner is gone; b's own capacity is 5
    assert join.put("b", 3, "b3") == ("a3", "b3")
    # the pair at 3 makes everything older unpairable: a2 and b1 are skipped
    assert sorted(d[:2] + (d[3],) for d in rec.drops[2:]) == [("a", 2, "skipped"), ("b", 1, "skipped")]
    assert join.pending("a") == 1 and join.pending("b") == 0  # a4 still waits
    assert_conserved(join)


def test_too_old_and_duplicate_items_are_refused_and_counted():
    join, rec = make()
    join.put("a", 5, "a5")
    join.put("b", 5, "b5")
    assert join.put("a", 4, "late") is None  # older than the last pair: its partner was dropped
    assert join.put("b", 5, "again") is None  # the seq was paired already
    assert join.pending("a") == join.pending("b") == 0
    assert counts(join, "a")["too_old"] == 1 and counts(join, "b")["duplicate"] == 1
    assert rec.drops == [("a", 4, "late", "too_old"), ("b", 5, "again", "duplicate")]
    assert join.put("a", 6, "a6") is None and join.put("b", 6, "b6") == ("a6", "b6")  # still pairs
    assert_conserved(join)


def test_a_second_item_of_a_waiting_seq_replaces_the_first():
    join, rec = make()
    join.put("a", 2, "first")
    join.put("a", 2, "second")
    assert join.pending("a") == 1 and counts(join, "a")["duplicate"] == 1
    assert rec.drops == [("a", 2, "first", "duplicate")]
    assert join.put("b", 2, "b") == ("second", "b")


def test_a_restarted_source_starts_the_join_afresh():
    join, rec = make(capacity=10)
    join.put("a", 1000, 1)
    join.put("b", 1000, 1)
    join.put("b", 1001, "waiting")
    assert join.put("a", 995, "late") is None and counts(join, "a")["too_old"] == 1  # within the gap
    assert join.put("a", 0, "a0") is None  # 1000 seqs back: the source counts from 0 again
    s = join.stats()
    assert s["restarts"] == 1 and s["last_matched"] is None and counts(join, "b")["cleared"] == 1
    assert ("b", 1001, "waiting", "cleared") in rec.drops
    assert join.put("b", 0, "b0") == ("a0", "b0")
    assert_conserved(join)


def test_restart_gap_is_configurable():
    join, _ = make(capacity=10, restart_gap=2)
    join.put("a", 10, 1)
    join.put("b", 10, 1)
    join.put("a", 8, "x")  # 2 below: too old
    join.put("a", 7, "y")  # 3 below: a restart
    assert counts(join, "a")["too_old"] == 1 and join.stats()["restarts"] == 1 and join.pending("a") == 1


def test_clear_forgets_waiting_items_and_the_last_pair():
    join, rec = make()
    join.put("a", 3, "a3")
    join.put("b", 3, "b3")
    join.put("a", 4, "a4")
    join.clear()
    assert join.pending("a") == 0 and join.stats()["last_matched"] is None
    assert rec.drops == [("a", 4, "a4", "cleared")]
    assert join.put("a", 1, "a1") is None and join.put("b", 1, "b1") == ("a1", "b1")  # not too old any more
    assert_conserved(join)


def test_callbacks_may_call_the_join_again():
    """Callbacks run after the lock is released: one that puts into the join does not deadlock."""
    join = SeqJoin(("a", "b"), 4)
    seen = []

    def chain(seq, a, b):
        seen.append(seq)
        if seq < 3:
            join.put("a", seq + 1, "x")
            join.put("b", seq + 1, "y")

    join.on_match = chain
    join.put("a", 0, "x")
    join.put("b", 0, "y")
    assert seen == [0, 1, 2, 3]


def test_without_callbacks_put_returns_the_match():
    join = SeqJoin(["x", "y"])
    assert join.put("x", 1, "p") is None and join.put("y", 1, "q") == ("p", "q")


def test_bad_arguments_are_refused_with_a_message():
    with pytest.raises(ValueError, match="two or more distinct"):
        SeqJoin(["a"])
    with pytest.raises(ValueError, match="two or more distinct"):
        SeqJoin(["a", "a"])
    for bad in (0, (1,), (1, 0), 2.5):
        with pytest.raises(ValueError, match="capacity"):
            SeqJoin(["a", "b"], bad)
    with pytest.raises(ValueError, match="restart_gap"):
        SeqJoin(["a", "b"], restart_gap=0)
    join = SeqJoin(["a", "b"])
    with pytest.raises(ValueError, match=r"unknown stream 'c'; this join has \['a', 'b'\]"):
        join.put("c", 1, None)
    with pytest.raises(TypeError):
        join.put("a", 1.5, None)
    assert join.stats()["streams"]["a"]["received"] == 0


@pytest.mark.parametrize("n_streams", [2, 3])
def test_threads_putting_at_once_pair_every_seq(n_streams):
    """One thread per stream, each in seq order: however they interleave, every seq is paired once."""
    n = 2000
    streams = [f"s{i}" for i in range(n_streams)]
    join, rec = make(streams, capacity=n)
    start = threading.Barrier(n_streams)

    def feed(name):
        start.wait(timeout=10)
        for seq in range(n):
            join.put(name, seq, (name, seq))

    threads = [threading.Thread(target=feed, args=(s,)) for s in streams]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
        assert not t.is_alive(), "a feeding thread did not finish in 30 s"
    assert sorted(m[0] for m in rec.matches) == list(range(n))
    assert all(m[1:] == tuple((s, m[0]) for s in streams) for m in rec.matches)
    assert rec.drops == [] and join.stats()["matched"] == n
    assert_conserved(join)


# ---------------------------------------------------------------------- properties
@st.composite
def ordered_streams(draw, n_streams):
    """Per stream, an increasing list of seqs, and one interleaving of all the puts."""
    seqs = [sorted(draw(st.sets(st.integers(0, 40), max_size=30))) for _ in range(n_streams)]
    tags = [k for k, s in enumerate(seqs) for _ in s]
    order = draw(st.permutations(tags))
    pos = [0] * n_streams
    puts = []
    for k in order:
        puts.append((k, seqs[k][pos[k]]))
        pos[k] += 1
    return seqs, puts


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 3).flatmap(lambda n: ordered_streams(n)))
def test_in_order_streams_pair_exactly_the_seqs_they_share(case):
    """Streams in seq order and room enough: the pairs are exactly the seqs all streams had, in order;
    every other item is skipped or still waiting, nothing is refused."""
    seqs, puts = case
    streams = [f"s{k}" for k in range(len(seqs))]
    join, rec = make(streams, capacity=64)
    for k, seq in puts:
        join.put(streams[k], seq, (k, seq))
    shared = sorted(set.intersection(*(set(s) for s in seqs)))
    assert [m[0] for m in rec.matches] == shared
    assert all(m[1:] == tuple((k, m[0]) for k in range(len(seqs))) for m in rec.matches)
    assert {d[3] for d in rec.drops} <= {"skipped"}
    last = shared[-1] if shared else None
    for k, name in enumerate(streams):
        c = counts(join, name)
        assert c["received"] == len(seqs[k]) and c["matched"] == len(shared)
        waiting = [s for s in seqs[k] if s not in shared and (last is None or s > last)]
        assert c["pending"] == len(waiting) and all(join.peek(name, s) == (k, s) for s in waiting)
    assert_conserved(join)


@settings(max_examples=300, deadline=None)
@given(cap=st.integers(1, 4), gap=st.integers(1, 8),
       puts=st.lists(st.tuples(st.integers(0, 2), st.integers(0, 30)), max_size=60))
def test_any_input_keeps_memory_bounded_and_accounts_for_every_item(cap, gap, puts):
    """Arbitrary order, repeats and restarts: each stream holds at most ``capacity`` items, every match
    joins items of one seq, and each item received is paired, dropped (reported once) or waiting."""
    join, rec = make(("a", "b", "c"), capacity=cap, restart_gap=gap)
    for n, (k, seq) in enumerate(puts):
        match = join.put("abc"[k], seq, (k, seq, n))
        if match is not None:
            assert [item[:2] for item in match] == [(0, seq), (1, seq), (2, seq)]
        assert all(join.pending(s) <= cap for s in "abc")
    assert_conserved(join)
    stats = join.stats()
    assert stats["matched"] == len(rec.matches)
    for s in "abc":
        for reason in REASONS:
            assert stats["streams"][s][reason] == sum(1 for d in rec.drops if d[0] == s and d[3] == reason)
