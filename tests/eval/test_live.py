"""The live mAP of the demo and the e2e tests, on a real bus: detections paired with the truth of their frame."""
from __future__ import annotations

import pytest

from r1det.bus import Detections, GroundTruth
from r1det.eval.live import LiveScore
from tests.helpers import wait_until


def test_pairs_detections_with_the_truth_of_their_frame_and_scores_only_the_classes_asked(node):
    gt = node.out_port("/r1sim/gt:o", GroundTruth, strict=True)
    dets = node.out_port("/detection/dets:o", Detections, strict=True)
    score = LiveScore(node, "/t/live")
    try:
        wait_until(lambda: gt.has_readers() and dets.has_readers(), 10, what="the scorer's ports connect")
        assert score.stop().frames == 0
        score.start()
        for seq in (2, 3):  # the mug found on both frames, the cup (not asked about) missed
            gt.write(GroundTruth(image_seq=seq, boxes=[[0, 0, 9, 9], [20, 20, 40, 40]], labels=["mug", "cup"],
                                 visible_px=[81, 400]))
            gt.write(GroundTruth(image_seq=seq, camera="torso", boxes=[[50, 50, 60, 60]], labels=["mug"],
                                 visible_px=[100]))  # another camera: not the detector's images
        dets.write(Detections(image_seq=2, boxes=[[0, 0, 9, 9]], scores=[0.9], labels=["mug"]))
        dets.write(Detections(image_seq=-1, classes=["mug"]))  # the class-list message: no frame
        dets.write(Detections(image_seq=3, boxes=[[0, 0, 9, 9], [60, 60, 70, 70]], scores=[0.8, 0.95],
                              labels=["mug", "mug"]))
        wait_until(lambda: score.frames() == 2, 10, what="two frames paired")
        result = score.stop(["mug"])
        # mug: the best-scored box is a false positive, then both true ones: precision 2/3 at every recall (11-point)
        assert (result.frames, result.boxes) == (2, 2)
        assert result.ap == {"mug": pytest.approx(2 / 3)}
        assert score.stop().ap.keys() == {"mug", "cup"} and score.stop().ap["cup"] == 0.0
    finally:
        score.close()
