"""The selector and the simulated teacher as real processes on loopback: the test publishes frames with
predictions and ground truth, and checks the self-label, the ask, the teacher's answer and both stats."""
from __future__ import annotations

import numpy as np

from r1det.bus import Annotation, AnnotationRequest, Detections, GroundTruth, Image, connect
from tests.helpers import wait_until

W, H = 80, 60


def frame(seq: int) -> Image:
    return Image.rgb(np.full((H, W, 3), 40 + seq, np.uint8), seq=seq)


def preds(seq: int, scores, labels) -> Detections:
    boxes = np.tile([[5, 5, 30, 30]], (len(scores), 1)).astype(np.float32).reshape(-1, 4)
    return Detections(seq=seq, image_seq=seq, boxes=boxes, scores=np.asarray(scores, np.float32),
                      labels=list(labels), classes=["mug", "cup"], width=W, height=H)


def truth(seq: int) -> GroundTruth:
    return GroundTruth(seq=seq, image_seq=seq, camera="head", labels=["mug", "cup"],
                       boxes=np.array([[1, 2, 20, 30], [40, 10, 70, 50]], np.float32) + seq,
                       visible_px=np.array([400, 20], np.int32))


def test_selector_self_labels_and_asks_and_the_teacher_answers(procs, node):
    procs.module("selector", "th_low=0.3", "th_high=0.5", "th_min=0.1", name="WSModule", node=node)
    procs.module("teacher", "min_visible_px=100", node=node)
    img_out = node.out_port("/t/image:o", Image, strict=True)
    det_out = node.out_port("/t/predictions:o", Detections, strict=True)
    gt_out = node.out_port("/t/gt:o", GroundTruth, strict=True)
    for src, dst in (("/t/image:o", "/WSModule/image:i"), ("/t/predictions:o", "/WSModule/predictions:i"),
                     ("/t/gt:o", "/teacher/gt:i"), ("/WSModule/ask:o", "/teacher/ask:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    anns = node.in_port("/t/annotations:i", Annotation, strict=True, connect=["/WSModule/annotations:o"])
    asks = node.in_port("/t/ask:i", AnnotationRequest, strict=True, connect=["/WSModule/ask:o"])
    replies = node.in_port("/t/reply:i", Annotation, strict=True, connect=["/teacher/reply:o"])
    for port in (img_out, det_out, gt_out):
        wait_until(port.has_readers, what=f"{port.name} connected")
    selector = node.rpc_client("/WSModule/rpc", timeout=10)
    teacher = node.rpc_client("/teacher/rpc", timeout=10)

    for s in (1, 2, 3):
        gt_out.write(truth(s))
    wait_until(lambda: teacher.ask("stats")["truth"]["kept"] == 3, what="the teacher keeps the truth")

    img_out.write(frame(1))                                  # before refine: ignored
    det_out.write(preds(1, [0.9], ["mug"]))
    wait_until(lambda: selector.ask("stats")["idle"] == {"image": 1, "predictions": 1}, what="idle input counted")
    assert selector.call("refine") == "ok refining"

    img_out.write(frame(2))                                  # confident: self-label
    det_out.write(preds(2, [0.9, 0.7], ["mug", "cup"]))
    a = anns.read(timeout=10)
    assert a is not None and (a.request_id, a.image_seq, a.annotator, a.labels) == ("self-2", 2, "self",
                                                                                     ["mug", "cup"])

    det_out.write(preds(3, [0.6, 0.05], ["mug", "cup"]))     # predictions first; one box below th_min: ask
    img_out.write(frame(3))
    r = asks.read(timeout=10)
    assert r is not None and r.request_id == "ws-3" and r.image.seq == 3 and r.reason.startswith("low_box")
    assert np.array_equal(r.image.data, frame(3).data) and r.labels == ["mug", "cup"]
    reply = replies.read(timeout=10)                         # the teacher answers from frame 3's truth
    assert reply is not None and (reply.request_id, reply.image_seq, reply.annotator) == ("ws-3", 3, "teacher")
    assert reply.labels == ["mug"] and np.array_equal(reply.boxes, truth(3).boxes[:1])  # cup: 20 px visible

    img_out.write(frame(4))                                  # a label with a space: refused and counted
    det_out.write(preds(4, [0.9], ["soda can"]))
    wait_until(lambda: selector.ask("stats")["refused"]["bad_label"] == 1, what="bad label refused")

    st = selector.ask("stats")
    assert st["seen"] == 2 and st["self_labelled"] == 1 and st["asked"]["low_box"] == 1 and st["skipped"] == 0
    assert sum(st["image_scores"]["counts"]) == 2
    assert selector.call("set th_high 0.95").startswith("ok")
    assert selector.call("set th_low 2.0").startswith("fail")  # th_low > th_high refused
    assert selector.call("stop") == "ok stopped" and selector.ask("stats")["active"] is False
    assert selector.call("frobnicate").startswith("fail unknown command")

    t = teacher.ask("stats")
    assert (t["requests"], t["images_annotated"], t["boxes_drawn"], t["dropped"]["total"]) == (1, 1, 1, 0)
    assert teacher.call("set noise 2.5") == "ok noise = 2.5"
