"""OnlineDetector end to end with a small real extractor (``tests/detection/fakes.py``, not product code)."""

from __future__ import annotations

import inspect
import os

import numpy as np
import pytest
import torch
from torchvision.ops import box_iou

from r1det.detection.offline.extractor import FeatureExtractor as OfflineExtractor
from r1det.detection.online.detector import DetectionResult, OnlineDetector
from r1det.eval.voc import evaluate_detections
from tests.detection.fakes import CONFIG, SIZE, PatchExtractor, draw, fitted_extractor, frames


@pytest.fixture(scope="module")
def extractor():
    return fitted_extractor()


@pytest.fixture()
def detector(extractor):
    det = OnlineDetector(extractor, CONFIG)
    det.train("red", frames("red", 10, seed=1))
    det.train("blue", frames("blue", 10, seed=2))
    return det


def best(dets: DetectionResult, label: str) -> tuple[float, torch.Tensor] | None:
    idx = [i for i, name in enumerate(dets.labels) if name == label]
    if not idx:
        return None
    i = max(idx, key=lambda k: float(dets.scores[k]))
    return float(dets.scores[i]), dets.boxes[i]


def test_the_stand_in_and_the_real_extractor_keep_the_protocol(extractor):
    """The detector tests mean something only if the stand-in does what the protocol says, as the real one does."""
    for cls in (OfflineExtractor, PatchExtractor):
        assert list(inspect.signature(cls.extract).parameters) == ["self", "images", "mode", "boxes"], cls
    img, boxes = draw("red", np.random.default_rng(0), others=("blue",))
    given = torch.tensor(np.stack([boxes["red"], boxes["blue"]]))
    (props, feats), = extractor.extract([img], "train", [given])
    assert torch.equal(props[:2], given)  # the given boxes first, unchanged and in order
    assert len(props) > 2 and feats.shape == (len(props), extractor.feature_dim)
    assert props.dtype == feats.dtype == torch.float32
    (test_props, _), = extractor.extract([img], "test")
    assert len(test_props) < len(props)  # fewer proposals at test time, as the real one


def test_trains_and_detects_the_right_class(detector):
    assert detector.classes == ["red", "blue"]
    rng = np.random.default_rng(50)
    for colour in ("red", "blue"):
        img, boxes = draw(colour, rng)
        dets = detector.predict(img)
        assert dets.boxes.shape == (len(dets), 4) and dets.scores.shape == (len(dets),)
        assert (dets.scores > 0).all() and (dets.scores[:-1] >= dets.scores[1:]).all()
        top = best(dets, colour)
        assert top is not None
        assert box_iou(top[1][None], torch.tensor(boxes[colour])[None])[0, 0] > 0.5  # a VOC hit
        other = best(dets, "blue" if colour == "red" else "red")
        assert other is None or other[0] < top[0]


def test_map_on_held_out_images(detector):
    rng = np.random.default_rng(77)
    dets, gts = [], []
    for k in range(8):
        img, boxes = draw("red" if k % 2 else "blue", rng, others=("green",))  # green: unknown clutter
        d = detector.predict(img)
        dets.append((d.boxes, d.scores, d.labels))
        known = {n: b for n, b in boxes.items() if n != "green"}
        gts.append((np.array(list(known.values())), list(known)))
    assert evaluate_detections(dets, gts).map > 0.8


def test_empty_cases(extractor, detector):
    assert len(OnlineDetector(extractor, CONFIG).predict(draw("red", np.random.default_rng(0))[0])) == 0
    plain = np.full((SIZE, SIZE, 3), 110, np.uint8)  # no patch: background proposals only
    dets = detector.predict(plain)
    assert len(dets) <= CONFIG.max_detections and len(dets.labels) == dets.boxes.shape[0]
    d = DetectionResult.empty()
    assert d.boxes.shape == (0, 4) and d.scores.shape == (0,) and d.labels == []


def test_max_detections_and_nms(extractor):
    import dataclasses

    det = OnlineDetector(extractor, dataclasses.replace(CONFIG, max_detections=1, score_threshold=-10.0))
    det.train("red", frames("red", 6, seed=1))
    assert len(det.predict(draw("red", np.random.default_rng(3))[0])) == 1
    det = OnlineDetector(extractor, dataclasses.replace(CONFIG, score_threshold=-10.0))
    det.train("red", frames("red", 6, seed=1))
    img = draw("red", np.random.default_rng(3))[0]
    d = det.predict(img)
    n_proposals = extractor.extract([img], "test")[0][0].shape[0]
    # every proposal passes the threshold; per-class NMS at 0.3 removes the overlapping ones
    assert 1 < len(d) < n_proposals


def test_class_nms_drops_lower_scoring_detections_of_other_classes_on_the_same_object(extractor):
    import dataclasses

    det = OnlineDetector(extractor, dataclasses.replace(CONFIG, score_threshold=-10.0))
    det.train("red", frames("red", 6, seed=1))
    det.train("blue", frames("blue", 6, seed=2))
    img = draw("red", np.random.default_rng(3))[0]
    full = det.predict(img)
    det.config = dataclasses.replace(det.config, class_nms_iou=0.5)  # a test-time setting: the same models
    cut = det.predict(img)
    both = {(lab, round(float(s), 6)) for lab, s in zip(full.labels, full.scores)}
    kept = {(lab, round(float(s), 6)) for lab, s in zip(cut.labels, cut.scores)}
    assert set(full.labels) == {"red", "blue"}  # every proposal passes the threshold for both classes
    assert kept < both  # a strict subset: class NMS only removes
    assert (cut.labels[0], float(cut.scores[0])) == (full.labels[0], float(full.scores[0]))
    for i, key in enumerate(zip(full.labels, full.scores)):
        if (key[0], round(float(key[1]), 6)) in kept:
            continue  # each dropped one overlaps a better detection of the other class that was kept
        better = [j for j in range(len(cut)) if cut.labels[j] != key[0] and cut.scores[j] > key[1]]
        assert better and float(box_iou(full.boxes[i][None], cut.boxes[better]).max()) > 0.2
    with pytest.raises(ValueError, match="class_nms_iou"):
        dataclasses.replace(CONFIG, class_nms_iou=0.0)


def test_a_lower_threshold_for_one_call_adds_detections_below_and_keeps_those_above(detector):
    img = draw("red", np.random.default_rng(3))[0]
    operating = detector.predict(img)
    ranked = detector.predict(img, score_threshold=-float("inf"))
    assert len(ranked) > len(operating) and float(ranked.scores.min()) <= CONFIG.score_threshold
    assert bool((ranked.scores[:-1] >= ranked.scores[1:]).all())  # best first
    above = ranked.scores > CONFIG.score_threshold
    assert torch.equal(ranked.boxes[above], operating.boxes) and torch.equal(ranked.scores[above], operating.scores)
    assert [lab for lab, k in zip(ranked.labels, above.tolist()) if k] == operating.labels
    assert len(detector.predict(img)) == len(operating)  # the configured threshold is kept
    with pytest.raises(ValueError, match="NaN"):
        detector.predict(img, score_threshold=float("nan"))


def test_forget_and_replace(detector):
    img = draw("red", np.random.default_rng(21))[0]
    assert "red" in detector.predict(img).labels  # builds the stacked scorer over both classes
    detector.forget("red")
    assert detector.classes == ["blue"]
    assert "red" not in detector.predict(img).labels  # the scorer follows the classifiers
    import dataclasses

    for name, dtype in (("bfloat16", torch.bfloat16), ("int8", torch.qint8), ("float32", torch.float32)):
        detector.config = dataclasses.replace(detector.config, score_dtype=name)  # and the configured dtype
        detector.predict(img)
        assert detector._scorer.dtype == dtype
    assert "red" not in detector.dataset.labels()
    assert all(f.source != "train:red" for f in detector.dataset.frames)
    with pytest.raises(ValueError, match="unknown class 'red'"):
        detector.forget("red")
    detector.train("blue", frames("blue", 4, seed=9))  # replaces blue's data
    assert sum(f.source == "train:blue" for f in detector.dataset.frames) == 4
    detector.forget_all()
    assert detector.classes == [] and len(detector.dataset) == 0


def test_refine_retrains_only_touched_classes_without_re_extracting(detector):
    red_before, blue_before = detector._classifiers["red"], detector._classifiers["blue"]
    rng = np.random.default_rng(11)
    samples = []
    for _ in range(5):
        img, boxes = draw("green", rng, others=("red",))
        samples.append((img, [("green", boxes["green"]), ("red", boxes["red"])]))
    samples.append((draw(None, rng)[0], []))  # a frame with nothing: negatives only
    calls = detector.extractor.calls
    reports = detector.refine(samples)
    assert detector.extractor.calls == calls + 1  # 6 images, one batch of 8
    assert [r.label for r in reports] == ["green", "red"]
    assert reports[0].n_batches <= CONFIG.minibootstrap.n_batches + 1
    assert detector.classes == ["red", "blue", "green"]  # a new label created a class
    assert detector._classifiers["red"] is not red_before
    assert detector._classifiers["blue"] is blue_before  # untouched
    calls = detector.extractor.calls
    detector.retrain(["blue"])
    assert detector.extractor.calls == calls  # cached features: no extraction
    assert detector._classifiers["blue"] is not blue_before
    img, boxes = draw("green", rng)
    top = best(detector.predict(img), "green")
    assert top is not None and box_iou(top[1][None], torch.tensor(boxes["green"])[None])[0, 0] > 0.5


def test_refine_trains_self_labels_only_of_classes_another_annotation_names(detector):
    rng = np.random.default_rng(12)
    samples, partial = [], []
    for k in range(6):
        img, boxes = draw("green", rng, others=("red",))
        if k < 2:  # the teacher names green
            samples.append((img, [("green", boxes["green"])]))
        else:  # self-labels: green right, and a sure but wrong "yellow" on the red object
            samples.append((img, [("green", boxes["green"]), ("yellow", boxes["red"])]))
        partial.append(k >= 2)
    frames = detector.prepare_refinement(samples, partial)
    assert [f.source for f in frames] == ["refine"] * 2 + ["refine:self"] * 4
    with pytest.raises(ValueError, match="partial flags"):
        detector.prepare_refinement(samples, partial[:3])
    reports = detector.refine_prepared(frames)
    assert [r.label for r in reports] == ["green"]
    assert detector.dataset.positives("green").shape[0] == 6  # the 6 frames' boxes of green, self-labels included
    mb = CONFIG.minibootstrap  # and the proposals on them
    assert reports[0].n_positives == detector.dataset.positives("green", mb.positive_iou, mb.positives_per_box).shape[0]
    assert 6 < reports[0].n_positives <= 6 * (1 + mb.positives_per_box)
    assert "yellow" not in detector.classes and "yellow" not in detector.dataset.labels()
    assert all(f.gt_labels == ["green", "yellow"] for f in frames[2:])  # the caller's frames unchanged
    assert [r.label for r in detector.refine_prepared(frames[2:], confirm_self_labels=False)] == ["green", "yellow"]
    assert "yellow" in detector.classes  # without the rule, as self-supervision alone trains


def test_save_and_load_model_and_dataset(detector, extractor, tmp_path):
    img = draw("red", np.random.default_rng(5))[0]
    before = detector.predict(img)
    detector.save_model(tmp_path / "m" / "model.pt")
    detector.save_dataset(tmp_path / "m" / "data.pt")
    assert sorted(os.listdir(tmp_path / "m")) == ["data.pt", "model.pt"]  # no temporary left
    other = OnlineDetector(extractor, CONFIG)
    other.load_model(tmp_path / "m" / "model.pt")
    assert other.classes == ["red", "blue"]
    after = other.predict(img)
    torch.testing.assert_close(after.boxes, before.boxes)
    torch.testing.assert_close(after.scores, before.scores)
    assert after.labels == before.labels
    other.load_dataset(tmp_path / "m" / "data.pt")
    assert len(other.dataset) == len(detector.dataset) and other.dataset.labels() == ["red", "blue"]
    torch.testing.assert_close(other.dataset.positives("red"), detector.dataset.positives("red"))
    reports = other.retrain()
    assert [r.label for r in reports] == ["red", "blue"]


def test_load_errors(detector, extractor, tmp_path):
    path = tmp_path / "model.pt"
    detector.save_model(path)
    other = OnlineDetector(extractor, CONFIG)
    with pytest.raises(FileNotFoundError):
        other.load_model(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match="junk.pt: not an r1det-model file: not a torch archive"):
        other.load_model(tmp_path / "junk.pt")
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.pt: damaged r1det-model file .* truncated"):
        other.load_model(tmp_path / "cut.pt")
    payload = torch.load(path, weights_only=True)
    del payload["refiners"]["red"]
    torch.save(payload, tmp_path / "part.pt")  # a well-formed file missing a class's refiner
    with pytest.raises(ValueError, match=r"part.pt: corrupted model file \(KeyError: 'red'\)"):
        other.load_model(tmp_path / "part.pt")
    torch.save({"format": "r1det-dataset", "version": 1, "feature_dim": 72, "frames": [{"proposals": 1}]},
               tmp_path / "bad_ds.pt")
    with pytest.raises(ValueError, match=r"bad_ds.pt: corrupted dataset file \(ValueError: invalid frame"):
        other.load_dataset(tmp_path / "bad_ds.pt")
    payload = torch.load(path, weights_only=True)
    torch.save({**payload, "version": 99}, tmp_path / "v99.pt")
    with pytest.raises(ValueError, match="version 99"):
        other.load_model(tmp_path / "v99.pt")
    with pytest.raises(ValueError, match="model.pt: not an r1det-dataset file"):
        other.load_dataset(path)
    small = OnlineDetector(PatchExtractor(channels=4), CONFIG)
    with pytest.raises(ValueError, match="dimension 72"):
        small.load_model(path)
    assert other.classes == []  # failed loads changed nothing


def test_input_errors(extractor, detector):
    det = OnlineDetector(extractor, CONFIG)
    img = draw("red", np.random.default_rng(0))[0]
    with pytest.raises(ValueError, match="frame list is empty"):
        det.train("red", [])
    with pytest.raises(ValueError, match="uint8"):
        det.train("red", [(img.astype(np.float32), [1, 2, 3, 4])])
    with pytest.raises(ValueError, match="x2 > x1"):
        det.train("red", [(img, [10, 10, 5, 20])])
    with pytest.raises(ValueError, match=r"\[4\] or \[G, 4\]"):
        det.train("red", [(img, [1, 2, 3])])
    with pytest.raises(ValueError, match="no boxes"):
        det.train("red", [(img, np.zeros((0, 4)))])
    with pytest.raises(ValueError, match="non-empty string"):
        det.train("", [(img, [1, 2, 30, 40])])
    with pytest.raises(ValueError, match="sample list is empty"):
        det.refine([])
    with pytest.raises(ValueError, match="unknown class"):
        detector.retrain(["nope"])
    with pytest.raises(ValueError, match="ProposalFeatures"):
        OnlineDetector(object())  # type: ignore[arg-type]


def test_extractor_without_boxes_argument_still_trains():
    ext = PatchExtractor(with_boxes_arg=False)
    det = OnlineDetector(ext, CONFIG)
    det.train("red", frames("red", 8, seed=1))
    img, boxes = draw("red", np.random.default_rng(8))
    top = best(det.predict(img), "red")
    assert top is not None and box_iou(top[1][None], torch.tensor(boxes["red"])[None])[0, 0] > 0.5


class CachingExtractor:
    """Test fixture: returns the same tensors for the same image, as a caching extractor would."""

    def __init__(self, inner: PatchExtractor) -> None:
        self.inner, self.feature_dim, self.normalizer = inner, inner.feature_dim, inner.normalizer
        self.cache: dict[int, list] = {}

    def extract(self, images, mode="test", boxes=None):
        if boxes is not None:
            return self.inner.extract(images, mode, boxes)
        return [self.cache.setdefault(id(img), self.inner.extract([img], mode)[0]) for img in images]


def test_predict_does_not_modify_the_extractors_tensors(extractor):
    det = OnlineDetector(CachingExtractor(extractor), CONFIG)
    det.train("red", frames("red", 6, seed=1))
    img = draw("red", np.random.default_rng(4))[0]
    first, second = det.predict(img), det.predict(img)
    assert len(first) > 0 and first.labels == second.labels
    torch.testing.assert_close(first.scores, second.scores)
