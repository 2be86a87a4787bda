"""The teaching join: frames and blob boxes paired by seq, each pair to the collector its box came from."""
from __future__ import annotations

import numpy as np

from r1det.detection.service.teaching import Collector, FrameBuffer

IMG = np.zeros((40, 60, 3), np.uint8)
BOX = np.array([5, 5, 25, 25], np.float32)


def test_each_pair_goes_to_the_collector_of_its_box():
    buf = FrameBuffer(capacity=10)
    old = Collector("old", target=5, buffer=buf)
    old.add_box(10, BOX)  # waits for frame 10
    new = Collector("new", target=5, buffer=buf)  # e.g. the old one timed out
    new.add_box(11, BOX + 1)
    buf.put(10, IMG)
    buf.put(11, IMG)
    assert old.count == 1 and new.count == 1
    assert new.samples[0][1].tolist() == (BOX + 1).tolist()
    assert buf.stats()["matched"] == 2


def test_boxes_that_can_never_meet_their_frame_are_refused():
    buf = FrameBuffer(capacity=3, pending=2)
    c = Collector("x", target=10, buffer=buf)
    for seq in range(1, 6):
        buf.put(seq, IMG)  # frames 1 and 2 are evicted
    assert buf.get(1) is None and buf.get(3) is IMG
    c.add_box(1, BOX)  # its frame is gone: waits ...
    c.add_box(4, BOX)  # ... until frame 4 pairs, which makes seq 1 unpairable
    assert c.count == 1 and c.refused == 1
    c.add_box(3, BOX)  # older than the last pair
    assert c.refused == 2
    for seq in (20, 21, 22):  # frames that never come: only two boxes may wait
        c.add_box(seq, BOX)
    assert c.refused == 3
    s = buf.stats()["streams"]
    assert s["box"]["skipped"] == 1 and s["box"]["too_old"] == 1 and s["box"]["evicted"] == 1
    assert s["box"]["pending"] == 2 and s["image"]["evicted"] == 2


def test_a_full_collector_takes_no_more_boxes():
    buf = FrameBuffer()
    c = Collector("x", target=1, buffer=buf)
    c.add_box(1, BOX)
    c.add_box(2, BOX)  # waits: the collector is not full yet
    buf.put(1, IMG)
    buf.put(2, IMG)
    assert c.done and c.count == 1 and c.refused == 0
    c.add_box(3, BOX)
    assert buf.stats()["streams"]["box"]["received"] == 2  # not even offered to the buffer
