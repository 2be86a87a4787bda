"""The supervised phase with the simulator at 640x480 (the demo runs at 320x240): the image size travels
in the Detections, so the gaze centres the held object in the larger image and the manager looks for it at
that image's centre (both assumed 320x240 before). One object taught and named, the shortest run that
shows it; the full story is tests/e2e/test_supervised_phase.py."""
from __future__ import annotations

import math
import time

import pytest

from r1det.boxes import centre
from r1det.bus import Detections
from tests.e2e.demo_app import FLOW_BUDGET, LEARN_BUDGET, hang_guard, launch_demo, status
from tests.helpers import wait_until

W, H = 640, 480
TRAIN_FRAMES = 60


@pytest.fixture
def app(bus, tmp_path, monkeypatch):
    yield from launch_demo(bus, tmp_path, monkeypatch, sim={"width": W, "height": H},
                           detection={"train_frames": TRAIN_FRAMES, "max_rate": 8.0, "train_timeout": LEARN_BUDGET},
                           manager={"poll_period": 0.2, "train_timeout": LEARN_BUDGET})


@hang_guard(objects=1, waits=30 + FLOW_BUDGET + 30 + 10)
def test_teach_and_name_one_object_at_640x480(app, node):
    sim = node.rpc_client("/sim/rpc", timeout=30)
    manager = node.rpc_client("/manager/rpc", timeout=30)
    obj = next(line.split()[0] for line in sim.call("objects").splitlines()[1:] if line.split()[2:] == ["test", "0"])
    spoken = obj.replace("_", " ")
    blobs = node.in_port("/t/roi:i", Detections, connect=["/blobExtractor/roi:o"])
    dets = node.in_port("/t/dets:i", Detections, connect=["/detection/dets:o"])

    assert sim.call(f"scene handheld {obj} mixed 0").startswith("ok")
    assert manager.call(f"have a look at this {spoken}") == f"ok Let me have a look at the {spoken}"
    # the gaze tracks the blob to the centre of the 640x480 image, (319.5, 239.5)
    def centred():
        m = blobs.read(timeout=0.5)
        return m is not None and (m.width, m.height) == (W, H) and math.dist(centre(m.boxes[0]), (319.5, 239.5)) < 40
    wait_until(centred, 30, 0, what="the gaze centring the blob in the 640x480 image")
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {obj}")
    assert status(manager)["last_reply"] == f"ok Excellent, now I know the {spoken}"

    msg = wait_until(lambda: (m := dets.read(timeout=0.5)) is not None and m.image_seq >= 0 and m, FLOW_BUDGET,
                     what="detections")
    assert (msg.width, msg.height) == (W, H) and msg.classes == [obj]
    # shown again, the head following it: after teaching the gaze goes home, where the object is off-centre
    # (a limit measured in docs/benchmarks.md, `r1det bench naming --head`), so the head looks at it as the
    # teacher asks. The same motion and seed replay the views it was taught on: this test is about the image
    # size, not about how well a class taught on 60 frames generalises to new views (the naming benchmark).
    assert sim.call(f"scene handheld {obj} mixed 0").startswith("ok")
    assert node.rpc_client("/gaze/rpc", timeout=30).call("track-blob") == "ok tracking the blob"
    wait_until(centred, 30, 0, what="the gaze centring the blob again")
    time.sleep(1.0)  # detections of frames with the object centred (the answer votes over the last second)
    replies, seen = [], []
    for _ in range(8):
        replies.append(manager.call("what is this"))
        if (m := dets.read(timeout=0.5)) is not None:
            seen.append([(label, round(float(score), 2), [round(float(v)) for v in box])
                         for box, score, label in zip(m.boxes, m.scores, m.labels)])
        time.sleep(1.0)
    # With the 320x240 centre assumed, the object's box (centred near (320, 240)) lies 200 px from the
    # centre looked at (160, 120), beyond the 64 px radius, and the answer could only be "I don't know".
    assert f"ok It is the {spoken}" in replies, (replies, seen)
    assert all(r in (f"ok It is the {spoken}", "ok I don't know") for r in replies), (replies, seen)
