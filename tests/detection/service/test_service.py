"""The detector's behaviour (states, teaching by blob boxes paired by seq, commands, files) without Zenoh."""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import numpy as np
import pytest

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.service import DetectorService, DetectorServiceConfig, Outputs
from r1det.detection.service.store import ModelStore, check_name
from r1det.detection.service.teaching import Collector, FrameBuffer
from r1det.modules.detector import draw_detections
from tests.detection.fakes import CONFIG, draw, fitted_extractor
from tests.helpers import Clock, run_until, wait_until


@pytest.fixture(scope="module")
def extractor():
    return fitted_extractor()


class Recorder(Outputs):
    def __init__(self) -> None:
        super().__init__(detections=self.on_dets, drawn=self.on_drawn, refine=self.on_refine)
        self.dets, self.pictures, self.refined = [], [], []

    def on_dets(self, seq, stamp, dets, classes):
        self.dets.append((seq, list(dets.labels), list(classes)))

    def on_drawn(self, seq, stamp, rgb, dets):
        self.pictures.append(draw_detections(rgb, dets))  # as the module draws them

    def on_refine(self, seq, stamp, rgb, dets):
        self.refined.append(seq)


def make(extractor, tmp_path, clock=time.monotonic, **cfg):
    out = Recorder()
    svc = DetectorService(OnlineDetector(extractor, CONFIG), ModelStore(tmp_path / "data"),
                          DetectorServiceConfig(**{"train_frames": 8, "min_box_px": 4, "train_stride": 1, **cfg}), out,
                          clock=clock)
    return svc, out


def teach(svc, colour: str, seed: int, start_seq: int, late_boxes: bool = False) -> None:
    """Frames and blob boxes as two ports would deliver them (boxes after or before their frame)."""
    rng = np.random.default_rng(seed)
    assert svc.command(["train", colour]).startswith("ok collecting 8 frames")
    assert svc.status()["state"] == "train"
    for k in range(12):
        img, boxes = draw(colour, rng)
        seq = start_seq + k
        if late_boxes:
            svc.on_box(seq, boxes[colour])  # the box arrives before its frame
            svc.on_image(seq, time.time(), img)
        else:
            svc.on_image(seq, time.time(), img)
            svc.on_box(seq, boxes[colour])
    svc.on_box(start_seq + 500, np.array([1, 1, 20, 20]))  # a box whose frame never came: not used
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="back to inference")


def test_teach_by_seq_then_detect_forget_and_reload(extractor, tmp_path):
    svc, out = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    teach(svc, "blue", 2, 100, late_boxes=True)
    st = svc.status()
    assert st["state"] == "inference" and st["last_trained"] == "blue" and st["classes"] == ["red", "blue"]
    assert [r["label"] for r in st["learned"]] == ["red", "blue"] and st["learned"][0]["frames"] == 8
    assert out.dets[-1] == (-1, [], ["red", "blue"])  # the class change is announced
    img, _ = draw("red", np.random.default_rng(50))
    svc.on_image(1000, time.time(), img)
    assert svc.work()
    seq, labels, classes = out.dets[-1]
    assert seq == 1000 and labels and labels[0] == "red" and classes == ["red", "blue"]
    assert out.pictures[-1].shape == img.shape and not np.array_equal(out.pictures[-1], img)  # boxes drawn
    # the model is saved as "last" after each change, and a new service reloads it
    assert ModelStore(tmp_path / "data").last() == {"model": "last"}
    again, _ = make(extractor, tmp_path)
    assert again.status()["classes"] == ["red", "blue"]
    assert svc.command(["forget", "red"]) == "ok forgot red"
    assert svc.command(["forget", "red"]).startswith("fail unknown class 'red'")
    assert make(extractor, tmp_path)[0].status()["classes"] == ["blue"]
    assert svc.command(["list", "classes"]) == "ok blue"
    assert svc.command(["forget", "all"]) == "ok forgot everything"
    assert svc.command(["list", "classes"]) == "ok (no classes)"


def test_commands_validate_and_refuse_when_busy(extractor, tmp_path):
    clock = Clock()
    svc, _ = make(extractor, tmp_path, clock=clock, train_timeout=0.3)
    assert svc.command(["train"]) == "fail usage: train <label>"
    assert svc.command(["train", "../mug"]).startswith("fail invalid label")
    assert svc.command(["save", "model", "../../etc/x"]).startswith("fail invalid name")
    assert svc.command(["load", "model", "nothing"]).startswith("fail no model named 'nothing'")
    assert svc.command(["load", "thing", "x"]).startswith("fail usage: load model <name>")
    assert svc.command(["stop", "refinement"]) == "fail I am not refining now"
    assert svc.command(["start", "refinement"]).startswith("fail no class to refine")
    # set <param> <value> is the module runtime's now (tests/modules/test_manager_module.py, tests/test_module.py)
    assert svc.command(["set", "nms_iou", "0.4"]) is None
    assert svc.command(["dance"]) is None  # the module runtime answers unknown commands
    assert svc.command(["train", "mug"]).startswith("ok")
    assert svc.command(["forget", "all"]).startswith("fail busy: learning mug")
    assert svc.command(["train", "cup"]).startswith("fail busy")
    clock.t += 0.35
    svc.work(timeout=0.01)  # no blob came: the teaching times out
    st = svc.status()
    assert st["state"] == "inference" and "timed out" in st["last_error"] and st["classes"] == []


def test_save_load_and_refinement_round(extractor, tmp_path):
    svc, out = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    assert svc.command(["save", "dataset", "session1"]).startswith("ok saved dataset session1")
    assert svc.command(["save", "model", "m1"]).startswith("ok saved model m1")
    assert svc.command(["list", "models"]) == "ok models: last, m1; datasets: session1"
    assert svc.command(["start", "refinement"]).startswith("ok refining")
    assert svc.status()["state"] == "refine"
    rng = np.random.default_rng(7)
    for seq in range(200, 206):
        img, boxes = draw("green", rng, others=("red",))
        svc.on_image(seq, time.time(), img)
        assert svc.work()
        assert out.refined[-1] == seq  # offered for annotation
        assert svc.on_annotation(seq, np.stack([boxes["green"], boxes["red"]]), ["green", "red"])
    assert not svc.on_annotation(999, np.zeros((1, 4)), ["green"])  # a frame never offered
    assert svc.command(["stop", "refinement"]) == "ok updating the model with 6 annotated frames"
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="back to inference")
    assert svc.status()["classes"] == ["red", "green"]  # an annotator's new label made a class
    # load the earlier dataset: every class is retrained from it (only red)
    assert svc.command(["load", "dataset", "session1"]).startswith("ok loaded dataset session1")
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="back to inference")
    assert svc.command(["load", "model", "m1"]) == "ok loaded model m1: 1 classes"


def test_worker_thread_and_rpc_run_concurrently(extractor, tmp_path):
    """Commands are answered while the worker scores frames on its own thread."""
    svc, out = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    stop = threading.Event()
    worker = threading.Thread(target=lambda: [svc.work(0.05) for _ in iter(stop.is_set, True)])
    worker.start()
    try:
        rng = np.random.default_rng(3)
        for seq in range(300, 320):
            svc.on_image(seq, time.time(), draw("red", rng)[0])
            assert json.loads(json.dumps(svc.status()))["state"] == "inference"
            time.sleep(0.01)
        wait_until(lambda: svc.status()["frames_scored"] >= 3, 10, interval=0.02, what="the worker scores 3 frames")
    finally:
        stop.set()
        worker.join(5)
    assert svc.status()["frames_scored"] >= 3


def test_collector_pairs_by_seq_and_refuses_bad_boxes():
    buf = FrameBuffer(capacity=3)
    img = np.zeros((40, 60, 3), np.uint8)
    c = Collector("x", target=2, buffer=buf, min_side=4)
    c.add_box(1, np.array([0, 0, 2, 2]))  # too small
    c.add_box(2, np.array([np.nan, 0, 10, 10]))  # not finite
    assert c.refused == 2
    c.add_box(5, np.array([50, 10, 90, 30]))  # before its frame; clipped to the image when paired
    buf.put(5, img)
    c.add_image(5, img)
    assert c.count == 1 and c.samples[0][1].tolist() == [50, 10, 60, 30]
    c.add_box(5, np.array([0, 0, 10, 10]))  # the same frame twice: ignored
    assert c.count == 1
    for seq in (6, 7, 8):
        buf.put(seq, img)
    assert buf.get(5) is None and len(buf) == 3  # evicted
    c.add_box(8, np.array([0, 0, 10, 10]))
    assert c.done and c.count == 2


def test_names_cannot_escape_the_data_dir(tmp_path):
    for bad in ("", "../x", "a/b", ".hidden", "a..b", "x" * 65, "sp ace"):
        with pytest.raises(ValueError, match="invalid name"):
            check_name(bad)
    store = ModelStore(tmp_path)
    assert store.path("model", "ok-name_1.v2") == tmp_path / "models" / "ok-name_1.v2.pt"
    assert store.last() == {}
    (tmp_path / "last.json").write_text("{not json")
    with pytest.raises(ValueError, match="last.json: not a valid last.json"):  # named (the service goes on)
        store.last()
    store.set_last("model", "m")  # replaces the damaged pointer
    assert store.last() == {"model": "m"}


def test_features_are_extracted_while_frames_are_still_collected(extractor, tmp_path):
    svc, _ = make(extractor, tmp_path)
    svc.config = dataclasses.replace(svc.config, train_frames=16)
    assert svc.command(["train", "red"]).startswith("ok collecting 16 frames")
    rng = np.random.default_rng(4)
    calls = extractor.calls
    for seq in range(8):
        img, boxes = draw("red", rng)
        svc.on_image(seq, time.time(), img)
        svc.on_box(seq, boxes["red"])
    assert svc.work(timeout=0.01)  # one batch of 8 extracted during collection
    assert extractor.calls == calls + 1 and svc.status()["state"] == "train"
    for seq in range(8, 16):
        img, boxes = draw("red", rng)
        svc.on_image(seq, time.time(), img)
        svc.on_box(seq, boxes["red"])
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="back to inference")
    assert extractor.calls == calls + 2  # the other 8 once collected; none extracted twice
    assert svc.status()["learned"][0]["frames"] == 16
    assert sum(f.source == "train:red" for f in svc.detector.dataset.frames) == 16


class InProcessServices:
    """The manager's Services with the real detector service in this process (gaze and explorer say ok)."""

    def __init__(self, svc: DetectorService) -> None:
        self.svc = svc

    def call(self, peer: str, command: str) -> str:
        if peer != "detector":
            return "ok"
        return "ok " + json.dumps(self.svc.status()) if command == "status" else self.svc.command(command.split())


def test_load_dataset_retrains_in_its_own_state_which_the_manager_does_not_take_for_training(extractor, tmp_path):
    from r1det.manager.dialogue import Dialogue

    svc, out = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    assert svc.command(["save", "dataset", "d1"]).startswith("ok saved dataset d1")
    assert svc.command(["load", "dataset", "d1"]) == "ok loaded dataset d1; retraining every class from it"
    st = svc.status()
    assert (st["state"], st["busy"], st["collecting"]) == ("retrain", "retrain", None)  # was "train": a teaching
    assert svc.command(["train", "cup"]) == "fail busy: retrain in progress; wait until the state is inference"
    assert svc.command(["list", "classes"]) == "ok red"
    manager = Dialogue(InProcessServices(svc))
    reply = manager.handle("Have a look at this mug!")
    assert not reply.ok and "retrain in progress" in reply.text and manager.state == "inference"
    while svc.status()["state"] != "inference":
        svc.work(timeout=0.05)
    assert svc.status()["classes"] == ["red"] and svc.status()["last_error"] == ""
    assert manager.handle("Have a look at this mug!").ok and manager.state == "supervised_train"
    assert svc.status()["state"] == "train" and svc.status()["collecting"]["label"] == "mug"


def test_busy_replies_in_each_state_of_the_running_service(extractor, tmp_path):
    svc, _ = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    assert svc.command(["save", "dataset", "d1"]).startswith("ok")
    now = [0.0]
    svc.clock = lambda: now[0]
    assert svc.command(["train", "mug"]).startswith("ok")  # train: collecting
    assert svc.command(["forget", "all"]) == "fail busy: learning mug; wait until the state is inference"
    assert svc.command(["load", "model", "last"]) == "fail busy: learning mug; wait until the state is inference"
    # (settings may change in every state: the module runtime's set, tests/modules/test_manager_module.py)
    assert svc.command(["cancel"]) == "ok stopped learning mug"  # given up (the manager: a peer restarted)
    assert svc.status()["state"] == "inference" and svc.status()["classes"] == ["red"]
    assert svc.command(["cancel"]) == "fail I am not learning now"
    assert svc.command(["train", "mug"]).startswith("ok")
    now[0] = svc.config.train_timeout + 1
    svc.work(timeout=0.01)  # no blob came: the teaching times out
    assert svc.status()["state"] == "inference"
    assert svc.command(["start", "refinement"]).startswith("ok refining")  # refine
    assert svc.command(["train", "cup"]) == "fail refining: stop refinement first"
    assert svc.command(["start", "refinement"]) == "ok already refining"
    rng = np.random.default_rng(9)
    img, boxes = draw("red", rng)
    svc.on_image(400, time.time(), img)
    assert svc.work()
    assert svc.on_annotation(400, boxes["red"][None], ["red"])
    assert svc.command(["stop", "refinement"]) == "ok updating the model with 1 annotated frames"  # refine update
    st = svc.status()
    assert (st["state"], st["busy"], st["refine"]["annotated"]) == ("refine", "refine", 0)
    for words in (["train", "cup"], ["forget", "red"], ["start", "refinement"], ["save", "model", "m"]):
        assert svc.command(words) == "fail busy: refine in progress; wait until the state is inference"
    assert svc.on_annotation(400, boxes["red"][None], ["red"])  # still in flight: taken within refine_grace
    now[0] += svc.config.refine_grace
    assert not svc.on_annotation(400, boxes["red"][None], ["red"])  # then annotations end with the round
    assert svc.status()["refine"]["refused"]["not_refining"] == 1
    while svc.status()["state"] != "inference":
        svc.work(timeout=0.05)
    assert svc.command(["stop", "refinement"]) == "fail I am not refining now"
    assert svc.command(["load", "dataset", "d1"]).startswith("ok loaded dataset d1")  # retrain
    assert svc.command(["stop", "refinement"]) == "fail busy: retrain in progress; wait until the state is inference"


def test_annotated_frames_are_extracted_as_they_arrive(extractor, tmp_path):
    svc, out = make(extractor, tmp_path)
    teach(svc, "red", 1, 0)
    assert svc.command(["start", "refinement"]).startswith("ok refining")
    rng = np.random.default_rng(5)
    step = svc.detector.config.extract_batch_size
    for seq in range(600, 600 + step):
        img, boxes = draw("green", rng, others=("red",))
        svc.on_image(seq, time.time(), img)
        assert svc.work() and out.refined[-1] == seq
        assert svc.on_annotation(seq, np.stack([boxes["green"], boxes["red"]]), ["green", "red"])
    assert svc.on_annotation(600, np.stack([boxes["green"]]), ["green"])  # annotated again: replaces the first
    calls, scored = extractor.calls, svc.status()["frames_scored"]
    img, boxes = draw("green", rng, others=("red",))
    svc.on_image(700, time.time(), img)
    assert svc.work()  # a full batch of annotated frames waits: extracted before the next frame is scored
    assert extractor.calls == calls + 1 and svc.status()["frames_scored"] == scored
    assert svc.work() and svc.status()["frames_scored"] == scored + 1 and out.refined[-1] == 700  # then the frame
    assert svc.on_annotation(700, np.stack([boxes["green"]]), ["green"])
    assert not svc.work(timeout=0.01)  # one annotated frame left: less than a batch, kept for the end
    calls = extractor.calls
    assert svc.command(["stop", "refinement"]) == f"ok updating the model with {step + 1} annotated frames"
    while svc.status()["state"] != "inference":
        svc.work(timeout=0.05)
    assert extractor.calls == calls + 1  # only the last frame was extracted at the end
    refined = [f for f in svc.detector.dataset.frames if f.source == "refine"]
    assert len(refined) == step + 1 and refined[0].gt_labels == ["green"]  # the replaced annotation, in its place
    assert svc.status()["classes"] == ["red", "green"] and svc.status()["last_error"] == ""


def test_refinement_validates_counts_by_annotator_and_takes_late_annotations(extractor, tmp_path):
    clock = Clock()
    svc, out = make(extractor, tmp_path, clock=clock)
    teach(svc, "red", 1, 0)
    assert svc.command(["start", "refinement"]).startswith("ok refining")
    rng = np.random.default_rng(3)
    frames = {}
    for seq in (800, 801, 802):
        frames[seq] = draw("green", rng, others=("red",))
        svc.on_image(seq, time.time(), frames[seq][0])
        assert svc.work() and out.refined[-1] == seq
    img, boxes = frames[800]
    two = np.stack([boxes["green"], boxes["red"]])
    assert svc.on_annotation(800, two, ["green", "red"], annotator="self")
    assert svc.on_annotation(801, boxes["red"][None], ["red"], annotator="tracker")
    # refused, counted by reason: never offered, labels a detector cannot learn, boxes off the image
    assert not svc.on_annotation(999, two, ["green", "red"], annotator="teacher")
    assert not svc.on_annotation(802, boxes["red"][None], ["red mug"], annotator="teacher")
    assert not svc.on_annotation(802, np.array([[-30.0, 0, 10, 10]]), ["red"], annotator="teacher")
    assert not svc.on_annotation(802, np.array([[5.0, 5, 5.5, 30]]), ["red"], annotator="teacher")
    refused = svc.status()["refine"]["refused"]
    assert {k: v for k, v in refused.items() if v} == {"unknown_frame": 1, "bad_label": 1, "box_outside": 1,
                                                        "box_too_small": 1}
    # a frame evicted meanwhile is annotated with its image attached (a human's answer, as the tracker sends it)
    assert svc.on_annotation(5000, two, ["green", "red"], image=img, annotator="teacher")
    assert svc.status()["refine"]["by"] == {"self": 1, "tracker": 1, "teacher": 1}
    assert svc.command(["stop", "refinement"]) == "ok updating the model with 3 annotated frames"
    clock.t += svc.config.refine_grace / 2
    assert svc.on_annotation(802, boxes["red"][None], ["red"], annotator="human:ada")  # sent before the stop
    assert svc.status()["busy"] == "refine" and svc.status()["state"] == "refine"
    clock.t += svc.config.refine_grace
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="updated")
    st = svc.status()
    assert st["last_error"] == "" and st["classes"] == ["red", "green"]  # a new label became a class
    assert st["last_refinement"]["by"] == {"self": 1, "tracker": 1, "teacher": 1, "human:ada": 1}
    last = st["last_refinement"]
    assert (last["images"], last["human"], last["round"]) == (4, 2, 1)
    assert sorted(f.source for f in svc.detector.dataset.frames if f.source.startswith("refine")) == [
        "refine", "refine", "refine", "refine:self"]  # a self-label is partial: see PARTIAL_SOURCE
