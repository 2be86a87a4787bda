"""The annotation tracker as a real process on loopback: the test node plays the detector (frames),
the selector (asks) and the human (answers); it reads the human ask, the forwarded answer, the
tracker's own answer, the exploration's pause/resume Bottles, and the stats."""
from __future__ import annotations

import numpy as np

from r1det.boxes import iou
from r1det.bus import Annotation, AnnotationRequest, Bottle, Image, connect
from tests.helpers import wait_until

NAME = "AnnotationsPropagator"
W, H = 320, 240
LABELS = ["mug_1", "book_2"]


def truth(t: int) -> np.ndarray:
    """Two rectangles (xyxy pixels) at frame t: the red one moves right, the blue one left."""
    return np.array([[40 + 2 * t, 60, 80 + 2 * t, 100], [220 - 2 * t, 140, 260 - 2 * t, 170]], np.float32)


def scene(t: int) -> np.ndarray:
    img = np.full((H, W, 3), 110, np.uint8)
    for k, (x1, y1, x2, y2) in enumerate(truth(t).astype(int)):
        img[y1:y2, x1:x2] = (200, 40, 40) if k == 0 else (40, 60, 210)
        img[y1 + 8:y1 + 14, x1:x2] = (60, 20, 20) if k == 0 else (20, 20, 90)
    return img


def ask(t: int) -> AnnotationRequest:
    return AnnotationRequest(seq=t, stamp=float(t), request_id=f"ws-{t}", image=Image.rgb(scene(t), seq=t),
                             boxes=np.zeros((0, 4), np.float32), labels=[], scores=[], reason="no_box: 0 boxes")


def test_tracker_process_asks_a_human_then_answers_itself(procs, node):
    procs.module("tracker", name=NAME, node=node)
    frames = node.out_port("/t/frames:o", Image, strict=True)
    asks = node.out_port("/t/asks:o", AnnotationRequest, strict=True)
    replies = node.out_port("/t/replies:o", Annotation, strict=True)
    for src, dst in (("/t/frames:o", f"/{NAME}/image:i"), ("/t/asks:o", f"/{NAME}/ask:i"),
                     ("/t/replies:o", f"/{NAME}/reply:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    to_detector = node.in_port("/t/ann:i", Annotation, strict=True, connect=[f"/{NAME}/annotations:o"])
    to_human = node.in_port("/t/human:i", AnnotationRequest, strict=True, connect=[f"/{NAME}/ask:o"])
    explore = node.in_port("/t/explore:i", Bottle, strict=True, connect=[f"/{NAME}/exploration:o"])
    for port in (frames, asks, replies):
        wait_until(port.has_readers, what=f"the tracker reads {port.name}")
    rpc = node.rpc_client(f"/{NAME}/rpc", timeout=10)
    assert rpc.call("propagate") == "ok propagating"

    # no tracks yet: the ask goes to the human and the exploration pauses
    frames.write(Image.rgb(scene(0), seq=0))
    asks.write(ask(0))
    human = wait_until(lambda: to_human.read(timeout=1), 20, what="the ask forwarded to a human")
    assert (human.request_id, human.seq, human.reason, human.image.seq) == ("ws-0", 0, "no_tracks", 0)
    assert explore.read(timeout=10).values == ["pause", "no_tracks"]

    # garbage first (an unknown id, a label with a space): dropped and counted; then the real answer
    replies.write(Annotation(request_id="ws-77", image_seq=0, boxes=truth(0), labels=LABELS, annotator="teacher"))
    replies.write(Annotation(request_id="ws-0", image_seq=0, boxes=truth(0), labels=["my mug", "book_2"],
                             annotator="teacher"))
    replies.write(Annotation(request_id="ws-0", image_seq=0, boxes=truth(0), labels=LABELS, annotator="teacher"))
    fwd = wait_until(lambda: to_detector.read(timeout=1), 20, what="the human answer forwarded")
    assert (fwd.request_id, fwd.annotator, fwd.image_seq, fwd.labels) == ("ws-0", "teacher", 0, LABELS)
    assert fwd.image is not None and fwd.image.seq == 0 and np.array_equal(fwd.image.data, scene(0))
    assert explore.read(timeout=10).values == ["resume"]

    # the tracks follow the rectangles; the next ask is answered by the tracker itself
    for t in range(1, 6):
        frames.write(Image.rgb(scene(t), seq=t))
    asks.write(ask(5))
    own = wait_until(lambda: to_detector.read(timeout=1), 20, what="the tracker's own answer")
    assert (own.request_id, own.annotator, own.image_seq, own.image) == ("ws-5", "tracker", 5, None)
    assert own.labels == LABELS and (np.diag(iou(own.boxes, truth(5))) > 0.7).all()

    stats = rpc.ask("stats")
    assert stats["asks"] == 2 and stats["answered_by_tracker"] == 1 and stats["sent_to_human"] == 1
    assert stats["by_cause"] == {"no_tracks": 1, "track_failed": 0, "overlap": 0, "too_old": 0, "drift": 0,
                                  "unseen": 0}
    assert stats["human_answers"] == 1 and stats["frames_tracked"] == 6 and stats["tracks"] == 2
    assert stats["dropped"] == {"reply_unknown": 1, "reply_bad": 1}
    assert rpc.call("max_time 5") == "ok max_time = 5.0" and rpc.ask("get max_time") == 5.0
    assert rpc.call("max_time -1").startswith("fail")
    assert rpc.call("interrupt") == "ok nothing pending"
    assert rpc.call("stop") == "ok stopped" and rpc.ask("stats")["propagating"] is False
    assert rpc.call("frobnicate").startswith("fail unknown command")
