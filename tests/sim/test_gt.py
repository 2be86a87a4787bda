import numpy as np
import pytest

from r1det.sim.gt import boxes_from_labels


def test_empty_label_image_gives_no_boxes():
    assert boxes_from_labels(np.full((24, 32), -1, np.int32), ["a"]) == []
    assert boxes_from_labels(np.zeros((0, 0), np.int32), []) == []


def test_boxes_from_synthetic_labels():
    lab = np.full((20, 30), -1, np.int32)
    lab[2:5, 3:9] = 0  # 18 px
    lab[10, 20] = 1  # 1 px
    boxes = boxes_from_labels(lab, ["a", "b"], min_visible_px=1)
    assert [(b.label, b.box, b.visible_px) for b in boxes] == [("a", (3.0, 2.0, 9.0, 5.0), 18),
                                                               ("b", (20.0, 10.0, 21.0, 11.0), 1)]
    assert [b.label for b in boxes_from_labels(lab, ["a", "b"], min_visible_px=2)] == ["a"]


def test_bad_label_shape():
    with pytest.raises(ValueError, match="2-D"):
        boxes_from_labels(np.zeros((2, 2, 2), np.int32), ["a"])


@pytest.mark.parametrize("camera", ["head", "torso"])
def test_rendered_boxes_are_tight_around_object_pixels(sim, camera):
    sim.scene_table(2, "A")
    frame = sim.render((camera,))
    label = sim.render_labels(camera)
    cam = frame.cameras[camera]
    names = [i.name for i in sim.catalog.instances]
    assert cam.gt, "no object visible"
    for b in cam.gt:
        mask = label == names.index(b.label)
        x1, y1, x2, y2 = (int(v) for v in b.box)
        assert mask.sum() == b.visible_px
        inside = np.zeros_like(mask)
        inside[y1:y2, x1:x2] = True
        assert not (mask & ~inside).any(), "object pixels outside its box"
        # tight: every border row/column of the box holds object pixels
        assert mask[y1, x1:x2].any() and mask[y2 - 1, x1:x2].any()
        assert mask[y1:y2, x1].any() and mask[y1:y2, x2 - 1].any()
        # the object's depth is finite and nearer than the far background
        d = cam.depth[mask]
        assert (d > 0.2).all() and (d < 1.5).all()


def test_min_visible_px_filters(catalog):
    from r1det.sim import SimConfig, Simulator

    with Simulator(SimConfig(width=64, height=48, min_visible_px=10**6), catalog=catalog) as s:
        s.scene_table(0, "A")
        assert s.render(("head",)).cameras["head"].gt == []
