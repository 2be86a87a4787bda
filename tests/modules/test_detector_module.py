"""The detector as a real process, killed with SIGKILL in the middle of a refinement round: nothing it
acknowledged is lost. Every annotation it counted before the kill (its ``status``'s ``annotations_total``)
was in its journal; restarted on the same data directory, it reloads the last model, recovers the journal
and updates the model with those annotations (``recovered``, ``last_refinement.recovered``)."""
from __future__ import annotations

import signal

import numpy as np

from r1det.bus import Annotation, Detections, Image, connect
from tests.detection.fakes import draw
from tests.helpers import wait_until

SETTINGS = ("train_frames=8", "train_stride=1", "min_box_px=4", "max_rate=30")


def start(procs, node):
    return procs.module("detector", *SETTINGS, name="detection", node=node, timeout=120)


def test_a_detector_killed_mid_refinement_recovers_every_acknowledged_annotation(procs, node):
    det = start(procs, node)
    rpc = node.rpc_client("/detection/rpc", timeout=30)
    frames = node.out_port("/t/img:o", Image, strict=True)
    blobs = node.out_port("/t/blob:o", Detections, strict=True)
    notes = node.out_port("/t/ann:o", Annotation, strict=True)
    for src, dst in (("/t/img:o", "/detection/img:i"), ("/t/blob:o", "/detection/annotations:i"),
                     ("/t/ann:o", "/detection/refine/annotations:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    for port in (frames, blobs, notes):
        wait_until(port.has_readers, what=f"the detector reads {port.name}")

    rng = np.random.default_rng(3)
    assert rpc.call("train red").startswith("ok collecting 8 frames")
    for seq in range(16):
        img, boxes = draw("red", rng)
        frames.write(Image.rgb(img, seq=seq))
        blobs.write(Detections(seq=seq, image_seq=seq, boxes=boxes["red"][None], scores=np.ones(1, np.float32),
                               labels=["blob"]))
    wait_until(lambda: rpc.ask("status")["classes"] == ["red"] and rpc.ask("status")["state"] == "inference", 120,
               0.2, what="red learned")
    assert rpc.call("start refinement").startswith("ok refining")
    for k in range(6):
        img, boxes = draw("green", rng, others=("red",))
        notes.write(Annotation(seq=k, image_seq=1000 + k, boxes=np.stack([boxes["green"], boxes["red"]]),
                               labels=["green", "red"], annotator="teacher", image=Image.rgb(img, seq=1000 + k)))
    wait_until(lambda: rpc.ask("status")["refine"]["annotations_total"] == 6, 30, 0.1,
               what="6 annotations acknowledged")
    acknowledged = rpc.ask("status")["refine"]["annotations_total"]

    det.send_signal(signal.SIGKILL)  # mid-round: no stop refinement, nothing saved but the journal
    assert det.wait(timeout=10) == -signal.SIGKILL
    start(procs, node)
    st = wait_until(lambda: (s := rpc.ask("status"))["state"] == "inference" and s["last_refinement"] and s, 120,
                    0.2, what="the recovered annotations applied")
    assert st["recovered"]["annotations"] == acknowledged == 6 and st["recovered"]["torn"] == 0, st["recovered"]
    assert st["last_refinement"]["recovered"] is True and st["last_refinement"]["images"] == 6
    assert st["last_refinement"]["by"] == {"teacher": 6} and st["classes"] == ["red", "green"]
