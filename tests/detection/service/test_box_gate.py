"""The teaching gate: one blob box in ``stride`` frames, by frame seq; the collector uses it."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.detection.service.box_gate import BoxGate
from r1det.detection.service.config import DetectorServiceConfig
from r1det.detection.service.teaching import Collector, FrameBuffer


def test_admits_one_frame_in_stride_by_seq():
    gate = BoxGate(3)
    assert [s for s in range(10) if gate.admit(s)] == [0, 3, 6, 9]
    assert gate.skipped == 6
    assert not gate.admit(11) and gate.admit(12)  # counted from the last admitted frame, not from 0


def test_a_gap_in_the_frames_is_no_reason_to_wait():
    gate = BoxGate(3)
    assert gate.admit(10) and gate.admit(17) and not gate.admit(18) and gate.admit(20)


def test_a_restarted_counter_starts_afresh():
    gate = BoxGate(5)
    assert gate.admit(1000) and gate.admit(2)  # the source restarted: seq went back
    assert not gate.admit(3)


def test_stride_one_admits_every_frame_and_bad_strides_are_refused():
    gate = BoxGate()
    assert all(gate.admit(s) for s in range(5)) and gate.skipped == 0
    with pytest.raises(ValueError, match="stride"):
        BoxGate(0)
    with pytest.raises(ValueError, match="train_stride"):
        DetectorServiceConfig(train_stride=0)


def test_collector_takes_one_box_in_stride_and_refused_boxes_do_not_move_the_gate():
    buf = FrameBuffer(capacity=20)
    img = np.zeros((40, 60, 3), np.uint8)
    c = Collector("x", target=3, buffer=buf, min_side=4, gate=BoxGate(2))
    for seq in range(8):
        buf.put(seq, img)
    c.add_box(0, np.array([0, 0, 2, 2]))  # too small: refused, not a sample, the gate is not moved
    for seq in range(1, 8):
        c.add_box(seq, np.array([0, 0, 10, 10]))
    assert c.done and c.count == 3 and c.refused == 1
    assert c.gate.skipped == 2  # frames 2 and 4 (1, 3 and 5 are the samples; 6, 7 come after the target)
