"""The detector's frame store: positives, negatives over the whole dataset, regression samples, forgetting."""

from __future__ import annotations

import pytest
import torch

from r1det.detection.online.dataset import PARTIAL_SOURCE, DetectionDataset, Frame, confirmed_self_labels

D = 3


def frame(proposals, gt_boxes, labels, source, first_id):
    """Features encode a unique row id in column 0, so sampled rows can be identified."""
    props = torch.tensor(proposals, dtype=torch.float32).reshape(-1, 4)
    gts = torch.tensor(gt_boxes, dtype=torch.float32).reshape(-1, 4)
    feats = torch.zeros(props.shape[0], D)
    feats[:, 0] = torch.arange(first_id, first_id + props.shape[0])
    gt_feats = torch.full((gts.shape[0], D), -1.0)
    gt_feats[:, 1] = torch.arange(gts.shape[0]).float()
    return Frame(props, feats, gts, list(labels), gt_feats, source, 100, 100)


A = [0.0, 0, 20, 20]


@pytest.fixture()
def dataset():
    ds = DetectionDataset(D)
    ds.add([
        # frame 0: class a; proposal 0 is the GT, 1 overlaps it (IoU 0.81), 2 far, 3 IoU 0.25
        frame([A, [0, 0, 18, 18], [50, 50, 70, 70], [12, 0, 32, 20]], [A], ["a"], "train:a", 0),
        # frame 1: class b only: every proposal is a negative of a
        frame([[0, 0, 20, 20], [30, 30, 40, 40]], [[30, 30, 40, 40]], ["b"], "train:b", 100),
        # frame 2: refinement frame with a and b
        frame([[0, 0, 19, 20], [60, 60, 90, 90]], [A, [60, 60, 90, 90]], ["a", "b"], "refine", 200),
        frame(torch.zeros(0, 4).tolist(), torch.zeros(0, 4).tolist(), [], "refine", 300),  # empty frame
    ])
    return ds


def ids(x: torch.Tensor) -> set[int]:
    return {int(v) for v in x[:, 0].tolist()}


def test_positives_and_labels(dataset):
    assert dataset.labels() == ["a", "b"]
    assert dataset.positives("a").shape == (2, D)
    assert dataset.positives("zzz").shape == (0, D)


def test_positives_can_include_the_proposals_on_a_gt_box(dataset):
    # frame 0: proposals 0 and 1 (IoU 1, 0.81); frame 2: proposal 0 (IoU 0.95); each frame's GT row first
    pos = dataset.positives("a", proposal_iou=0.8)
    assert pos[:, 0].tolist() == [-1, 0, 1, -1, 200]
    assert ids(dataset.positives("a", proposal_iou=0.9)) == {-1, 0, 200}
    assert dataset.positives("a", proposal_iou=1.0).shape == (2, D)  # 1.0: the GT boxes only
    capped = dataset.positives("a", proposal_iou=0.8, per_box=1, generator=torch.Generator().manual_seed(0))
    assert capped[:3, 0].tolist()[0] == -1 and capped[1, 0] in (0, 1) and capped[2:, 0].tolist() == [-1, 200]


def test_negatives_over_the_whole_dataset(dataset):
    gen = torch.Generator().manual_seed(0)
    neg = dataset.sample_negatives("a", 1000, 0.3, gen)
    assert ids(neg) == {2, 3, 100, 101, 201}  # IoU < 0.3 with every GT of a; all of frame 1
    assert neg.shape[0] == 5  # without replacement
    few = dataset.sample_negatives("a", 2, 0.3, gen)
    assert few.shape == (2, D) and ids(few) <= {2, 3, 100, 101, 201}
    assert ids(dataset.sample_negatives("b", 1000, 0.3, gen)) == {0, 1, 2, 3, 100, 200}
    assert DetectionDataset(D).sample_negatives("a", 10, 0.3, gen).shape == (0, D)


def test_a_self_labelled_frame_gives_negatives_only_to_the_classes_it_labels(dataset):
    # the detector found b only: a may well be on this frame, unseen, so none of its proposals is a negative of a
    dataset.add([frame([[0, 0, 20, 20], [30, 30, 40, 40], [70, 0, 90, 20]], [[30, 30, 40, 40]], ["b"],
                       PARTIAL_SOURCE, 400)])
    gen = torch.Generator().manual_seed(0)
    assert ids(dataset.sample_negatives("a", 1000, 0.3, gen)) == {2, 3, 100, 101, 201}  # as without it
    assert {400, 402} <= ids(dataset.sample_negatives("b", 1000, 0.3, gen))  # b's background on it: negatives
    assert 401 not in ids(dataset.sample_negatives("b", 1000, 0.3, gen))
    assert dataset.positives("b").shape == (3, D)


def test_self_labels_are_kept_only_for_classes_another_annotation_of_the_update_names():
    human = frame([A, [30, 30, 40, 40]], [A], ["a"], "refine", 0)
    both = frame([A, [30, 30, 40, 40]], [A, [30, 30, 40, 40]], ["a", "zz"], PARTIAL_SOURCE, 10)
    only_wrong = frame([A], [A], ["zz"], PARTIAL_SOURCE, 20)
    confirmed = frame([A], [A], ["a"], PARTIAL_SOURCE, 30)
    kept, left_out = confirmed_self_labels([human, both, only_wrong, confirmed])
    assert left_out == {"zz": 2}
    assert [f.gt_labels for f in kept] == [["a"], ["a"], ["a"]]  # the frame naming only "zz" is dropped
    assert kept[0] is human and kept[2] is confirmed  # untouched frames are not copied
    trimmed = kept[1]
    assert trimmed.source == PARTIAL_SOURCE and torch.equal(trimmed.gt_boxes, torch.tensor([A]))
    assert trimmed.gt_features.shape == (1, D) and trimmed.gt_features[0, 1] == 0  # the row of "a"
    assert torch.equal(trimmed.features, both.features)  # its proposals stay: negatives of "a"
    assert both.gt_labels == ["a", "zz"]  # the frames given are not changed
    # a full frame naming a class confirms it, even a human's frame without the class's box elsewhere
    assert confirmed_self_labels([only_wrong, frame([A], [A], ["zz"], "refine", 40)])[1] == {}
    assert confirmed_self_labels([only_wrong]) == ([], {"zz": 1})  # self-labels alone: nothing confirmed


def test_regression_samples_include_gt(dataset):
    feats, props, targets = dataset.regression_samples("a", 0.6)
    # frame 0: proposals 0 and 1 (IoU 1, 0.81) + GT; frame 2: proposal 0 + GT
    assert feats.shape == (5, D) and props.shape == (5, 4) and targets.shape == (5, 4)
    assert (targets == torch.tensor(A)).all()
    assert (feats[:, 0] == -1).sum() == 2  # the GT rows carry GT features
    empty = dataset.regression_samples("zzz", 0.6)
    assert [t.shape[0] for t in empty] == [0, 0, 0]


def test_remove_label(dataset):
    dataset.remove_label("a")
    assert [f.source for f in dataset.frames] == ["train:b", "refine", "refine"]
    assert dataset.frames[1].gt_labels == ["b"] and dataset.frames[1].gt_features.shape == (1, D)
    assert dataset.labels() == ["b"]


def test_state_roundtrip_and_errors(dataset):
    other = DetectionDataset(D)
    other.load_state_dict(dataset.state_dict())
    assert len(other) == 4 and other.labels() == ["a", "b"]
    torch.testing.assert_close(other.positives("a"), dataset.positives("a"))
    with pytest.raises(ValueError, match="inconsistent shapes"):
        DetectionDataset(D + 1).load_state_dict(dataset.state_dict())
    with pytest.raises(ValueError, match="invalid frame"):
        other.load_state_dict({"frames": [{"proposals": torch.zeros(0, 4)}]})
    with pytest.raises(ValueError, match="dimension 3"):
        other.add([Frame(torch.zeros(1, 4), torch.zeros(1, 5), torch.zeros(0, 4), [], torch.zeros(0, 5),
                         "refine", 1, 1)])
