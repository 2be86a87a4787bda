"""The annotator's request queue without a bus or a browser: first answer wins, timeouts, a full queue,
and every kind of bad answer refused with its status and reason, counted."""
from __future__ import annotations

import math

import numpy as np
import pytest

from r1det.bus import AnnotationRequest, Image
from r1det.web.queue import AnnotationQueue, QueueConfig, ReplyError
from tests.helpers import Clock

W, H = 64, 48


def request(rid: str = "ws-3", seq: int = 3, n: int = 1) -> AnnotationRequest:
    img = Image.rgb(np.zeros((H, W, 3), np.uint8), seq=seq)
    return AnnotationRequest(seq=seq, request_id=rid, image=img, boxes=np.tile([[1.5, 2, 20, 30]], (n, 1)),
                             labels=["mug"] * n, scores=np.full(n, 0.3), reason="low_box")


def answer(rid: str = "ws-3", boxes=((1.5, 2, 20, 30),), labels=("mug",), name: str = "alice") -> dict:
    return {"request_id": rid, "annotator": name, "boxes": [list(b) for b in boxes], "labels": list(labels)}


def test_the_first_answer_wins_and_carries_exactly_the_boxes_given():
    q = AnnotationQueue()
    assert q.ask(request()) == (True, [])
    ann = q.answer(answer(boxes=[(1.5, 2, 20, 30), (30, 10, 64, 48)], labels=["mug", "cup"]))
    assert (ann.request_id, ann.image_seq, ann.seq, ann.annotator) == ("ws-3", 3, 3, "human:alice")
    assert ann.boxes.dtype == np.float32 and ann.boxes.tolist() == [[1.5, 2, 20, 30], [30, 10, 64, 48]]
    assert ann.labels == ["mug", "cup"] and not q.pending
    with pytest.raises(ReplyError) as e:
        q.answer(answer(name="bob"))
    assert e.value.status == 409 and "answered by human:alice" in str(e.value)
    assert q.stats() == {"requests": 1, "answered": 1, "boxes": 2, "timed_out": 0, "dropped": 0, "withdrawn": 0,
                         "open": 0, "refused": {"ended": 1}}


def test_nothing_here_is_an_empty_annotation():
    q = AnnotationQueue()
    q.ask(request())
    ann = q.answer(answer(boxes=[], labels=[]))
    assert ann.boxes.shape == (0, 4) and ann.labels == []


def test_requests_time_out_and_a_full_queue_drops_the_oldest():
    clock = Clock()
    q = AnnotationQueue(QueueConfig(timeout=10.0, max_pending=2), clock=clock)
    q.ask(request("a"))
    clock.t += 1
    q.ask(request("b"))
    clock.t += 6
    assert q.ask(request("c")) == (True, ["a"])                # full: the oldest goes
    clock.t += 3.9
    assert q.expire() == []
    clock.t += 0.1
    assert q.expire() == ["b"] and list(q.pending) == ["c"]   # b waited 10 s, c 4 s
    with pytest.raises(ReplyError) as e:
        q.answer(answer("b"))
    assert e.value.status == 409 and "timed out" in str(e.value)
    assert q.stats()["timed_out"] == 1 and q.stats()["dropped"] == 1


def test_the_robot_withdraws_one_request_or_all():
    q = AnnotationQueue()
    for rid in ("a", "b", "c"):
        q.ask(request(rid))
    assert q.withdraw("b") == ["b"] and q.withdraw("b") == [] and q.withdraw() == ["a", "c"]
    with pytest.raises(ReplyError) as e:
        q.answer(answer("a"))
    assert e.value.status == 409 and "withdrawn by the robot" in str(e.value)
    assert q.stats()["withdrawn"] == 3 and q.stats()["open"] == 0


def test_bad_and_repeated_requests_are_refused():
    q = AnnotationQueue()
    assert q.ask(request("")) == (False, [])
    assert q.ask(AnnotationRequest(request_id="d", image=Image.depth(np.ones((H, W))))) == (False, [])
    q.ask(request("x"))
    assert q.ask(request("x")) == (False, [])
    assert q.stats()["refused"] == {"bad_request": 2, "duplicate": 1} and list(q.pending) == ["x"]


@pytest.mark.parametrize("body, status, reason", [
    ([1, 2], 400, "malformed"),
    ({**answer(), "extra": 1}, 400, "malformed"),
    ({**answer(), "request_id": 7}, 400, "malformed"),
    (answer(rid="nope"), 404, "unknown_id"),
    (answer(name="a b"), 400, "bad_name"),
    (answer(name=""), 400, "bad_name"),
    (answer(boxes=[(1, 2, 3)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, "3", 4)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, True, 4)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, None, 4)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, math.nan, 4)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, math.inf, 4)]), 400, "bad_boxes"),
    (answer(boxes=[(1, 2, 10**400, 4)]), 400, "bad_boxes"),   # JSON's big integers: no float holds it (fuzz)
    (answer(boxes=[(1, 2, -10**309, 4)]), 400, "bad_boxes"),
    (answer(boxes=[(10, 2, 5, 4)]), 400, "bad_boxes"),        # x2 < x1
    (answer(boxes=[(0, 0, W + 5, 10)]), 400, "bad_boxes"),     # outside the image
    (answer(boxes=[(-5, 0, 10, 10)]), 400, "bad_boxes"),
    (answer(labels=["soda can"]), 400, "bad_labels"),          # a space
    (answer(labels=["a/b"]), 400, "bad_labels"),               # a slash
    (answer(labels=[3]), 400, "bad_labels"),
    (answer(labels=[]), 400, "bad_boxes"),                     # 1 box, 0 labels
    ({**answer(), "boxes": "1 2 3 4"}, 400, "malformed"),
    (answer(boxes=[(1, 1, 5, 5)] * 65, labels=["a"] * 65), 400, "too_many_boxes"),
])
def test_a_bad_answer_is_refused_with_a_reason_and_the_request_stays_open(body, status, reason):
    q = AnnotationQueue()
    q.ask(request())
    with pytest.raises(ReplyError) as e:
        q.answer(body)
    assert (e.value.status, e.value.reason) == (status, reason) and str(e.value)
    assert list(q.pending) == ["ws-3"] and q.refused == {reason: 1}
    assert q.answer(answer()).annotator == "human:alice"       # still answerable


def test_settings_are_checked():
    with pytest.raises(ValueError):
        QueueConfig(timeout=0)
    with pytest.raises(ValueError):
        QueueConfig(max_pending=0)
