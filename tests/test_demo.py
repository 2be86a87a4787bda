"""The demo's blob-quality tally, on a real bus: blob boxes paired with the true boxes of their frames."""
from __future__ import annotations

import pytest

from r1det.bus import Detections, GroundTruth
from r1det.demo import BlobQuality
from tests.helpers import wait_until


def blob(seq: int, box: list[float]) -> Detections:
    return Detections(image_seq=seq, boxes=[box], scores=[1.0], labels=["blob"])


def test_blob_quality_pairs_by_frame_and_keeps_a_bounded_memory(node):
    gt = node.out_port("/r1sim/gt:o", GroundTruth, strict=True)
    roi = node.out_port("/blobExtractor/roi:o", Detections, strict=True)
    quality = BlobQuality(node, capacity=4)
    try:
        wait_until(lambda: gt.has_readers() and roi.has_readers(), 10, what="the tally's ports connect")
        quality.watch("mug")
        gt.write(GroundTruth(image_seq=1, camera="side", boxes=[[0, 0, 9, 9]], labels=["mug"], visible_px=[81]))
        gt.write(GroundTruth(image_seq=1, boxes=[[0, 0, 9, 9]], labels=["cup"], visible_px=[81]))  # not the mug
        for seq in range(1, 11):
            gt.write(GroundTruth(image_seq=seq, boxes=[[10, 10, 30, 30], [0, 0, 5, 5]], labels=["mug", "cup"],
                                 visible_px=[400, 25]))

        def truth() -> dict:
            return quality.join.stats()["streams"]["truth"]
        wait_until(lambda: truth()["received"] == 10, 10, what="the ten head-camera truths of the mug")
        assert truth()["pending"] == 4 and truth()["evicted"] == 6  # only the newest 4 are kept
        roi.write(blob(2, [10, 10, 30, 30]))   # its truth was evicted: skipped by the pair at 9
        roi.write(blob(9, [10, 10, 30, 30]))   # IoU 1
        roi.write(blob(10, [20, 10, 40, 30]))  # IoU 200 / 600
        roi.write(blob(8, [10, 10, 30, 30]))   # older than the pair at 10: too old
        wait_until(lambda: quality.join.stats()["streams"]["blob"]["received"] == 4, 10, what="the four blob boxes")
        assert quality.ious() == pytest.approx([1.0, 1 / 3])
        b = quality.join.stats()["streams"]["blob"]
        assert b["skipped"] == 1 and b["too_old"] == 1 and b["pending"] == 0
        roi.write(blob(11, [10, 10, 30, 30]))  # waits for a truth that never comes
        wait_until(lambda: quality.join.stats()["streams"]["blob"]["pending"] == 1, 10, what="a waiting blob box")
        quality.watch("")  # between objects: nothing is kept
        s = quality.join.stats()
        assert quality.ious() == [] and s["last_matched"] is None
        assert s["streams"]["blob"]["pending"] == 0 and s["streams"]["blob"]["cleared"] == 1
    finally:
        quality.close()


def test_with_annotator_puts_the_web_page_where_the_teacher_was():
    from r1det.demo import with_annotator
    from r1det.launcher import check_manifest, load_manifest

    demo = load_manifest("demo")
    app = with_annotator(demo, timeout=90.0)
    check_manifest(app)                                    # every port exists, every type matches
    kinds = [m.kind for m in app.modules]
    assert "teacher" not in kinds and kinds.count("annotator") == 1
    annotator = next(m for m in app.modules if m.kind == "annotator")
    assert annotator.config == {"timeout": 90.0, "interrupt_rpc": "/AnnotationsPropagator/rpc",
                                "manager_rpc": "/manager/rpc", "selector_rpc": "/WSModule/rpc",
                                "tracker_rpc": "/AnnotationsPropagator/rpc"}
    conns = set(app.connections)
    assert {("/AnnotationsPropagator/ask:o", "/annotator/ask:i"),
            ("/annotator/reply:o", "/AnnotationsPropagator/reply:i"),
            ("/r1sim/head/rgbImage:o", "/annotator/view:i"), ("/detection/dets:o", "/annotator/dets:i"),
            ("/manager/speak:o", "/annotator/speak:i"), ("/manager/annotate:o", "/annotator/cmd:i")} <= conns
    assert not any("/teacher/" in a + b for a, b in conns)
    assert conns - set(demo.connections) == {c for c in conns if "/annotator/" in c[0] + c[1]}  # nothing else moved
    with pytest.raises(ValueError, match="no teacher"):
        with_annotator(app)
