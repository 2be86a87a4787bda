"""The table top's domain shift: each factor does what docs/sim.md says, alone, and the plain table stays."""
from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pytest

from r1det.sim import SimConfig, Simulator
from r1det.sim.layout import NEAR_AREA
from r1det.sim.shift import FAR_AREA, SHIFT_FACTORS, check_factors, poses_of
from r1det.sim.simulator import TABLE_NECK_PITCH
from r1det.sim.world import TABLE_TOP_Z

SCENES = [(g, a) for g in range(5) for a in "AB"]


def _centres(sim, names):
    return np.array([sim.object_pose(n)[0] for n in names])


def _lowest_point(sim, name) -> float:
    """Lowest z (metres) of the object's geoms' bounding boxes, in the world."""
    m, d = sim.model, sim.data
    low = np.inf
    for g in sim._world.object_geoms[name]:
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        corners = c + h * np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
        z = d.geom_xpos[g][2] + corners @ d.geom_xmat[g].reshape(3, 3)[2]
        low = min(low, float(z.min()))
    return low


def test_factor_names_are_checked():
    assert check_factors(["camera", "viewpoint"]) == ("viewpoint", "camera")
    assert check_factors(()) == ()
    with pytest.raises(ValueError, match="unknown table shift factor.*blur.*known: viewpoint"):
        check_factors(["room", "blur"])
    with pytest.raises(ValueError, match="blur"):
        SimConfig(table_shift=("blur",))
    assert SimConfig().table_shift == SHIFT_FACTORS


def test_without_factors_the_table_is_the_plain_one(sim):
    for g, a in SCENES:
        info = sim.scene_table(g, a, shift=())
        assert info.shift == () and info.distractors == []
        assert set(info.poses.values()) <= {"upright", "face_up"}
        assert info.home == {"neck_pitch": TABLE_NECK_PITCH}
        assert all(NEAR_AREA.contains(p) for p in _centres(sim, info.objects)[:, :2])


def test_the_default_scene_has_every_factor(sim):
    info = sim.scene_table(2, "A")
    assert info.shift == SHIFT_FACTORS and info.distractors


def test_viewpoint_puts_the_objects_farther_away_and_smaller(sim):
    near_px, far_px = [], []
    for g, a in SCENES:
        for shift, px in (((), near_px), (("viewpoint",), far_px)):
            info = sim.scene_table(g, a, shift=shift)
            px += [(b.box[2] - b.box[0]) * (b.box[3] - b.box[1]) for b in sim.render(("head",)).cameras["head"].gt]
        cam, _ = sim.camera_pose("head")
        centres = _centres(sim, info.objects)
        assert all(FAR_AREA.contains(p) for p in centres[:, :2])
        dist = np.linalg.norm(centres - cam, axis=1)
        assert dist.min() > 0.5 and dist.max() < 1.0, dist
    assert np.median(far_px) < 0.75 * np.median(near_px)


def test_poses_rest_on_the_table_and_each_stable_pose_occurs(sim):
    seen: dict[str, set[str]] = {}
    for seed in range(12):
        for g, a in SCENES:
            info = sim.scene_table(g, a, seed=seed, shift=("poses", "clutter"))
            for name in info.objects + info.distractors:
                category = sim.catalog.get(name).category
                assert info.poses[name] in poses_of(category)
                seen.setdefault(category, set()).add(info.poses[name])
                low = _lowest_point(sim, name)
                assert TABLE_TOP_Z <= low <= TABLE_TOP_Z + 0.001, (name, info.poses[name], low)
    for category, poses in seen.items():
        assert poses == set(poses_of(category)), category  # every stable pose occurs


def test_clutter_adds_distractors_without_boxes_and_objects_touch(sim):
    pretrain = {i.name for i in sim.catalog.pretrain}
    lookalikes = total = touching = overlapping = 0
    for g, a in SCENES:
        info = sim.scene_table(g, a, shift=("clutter",))
        assert 1 <= len(info.distractors) <= 2 and set(info.distractors) <= pretrain
        categories = {sim.catalog.get(n).category for n in info.objects}
        lookalikes += sum(sim.catalog.get(n).category in categories for n in info.distractors)
        total += len(info.distractors)
        gt = sim.render(("head",)).cameras["head"].gt
        assert {b.label for b in gt} <= set(info.objects)
        labels = set(np.unique(sim.render_labels("head")).tolist())
        names = [i.name for i in sim.catalog.instances]
        assert any(names.index(n) in labels for n in info.distractors)  # seen, but not boxed
        on_table = info.objects + info.distractors
        xy = _centres(sim, on_table)[:, :2]
        r = [max(sim._world.geometry[n].half_extents[:2]) for n in on_table]
        gaps = [np.linalg.norm(xy[i] - xy[j]) - r[i] - r[j] for i in range(len(xy)) for j in range(i)]
        touching += min(gaps) < 0.015
        boxes = np.array([b.box for b in gt])
        overlapping += any(min(b1[2], b2[2]) > max(b1[0], b2[0]) and min(b1[3], b2[3]) > max(b1[1], b2[1])
                           for i, b1 in enumerate(boxes) for b2 in boxes[:i])
    assert 0.25 <= lookalikes / total <= 0.75
    assert touching >= 8 and overlapping >= 8, (touching, overlapping)


def test_each_factor_draws_from_its_own_stream(sim):
    def state(shift):
        info = sim.scene_table(1, "B", shift=shift)
        return info, sim.data.mocap_pos.copy(), sim._room.look

    all_on, pos_all, look_all = state(SHIFT_FACTORS)
    _, pos_no_room, _ = state(tuple(f for f in SHIFT_FACTORS if f != "room"))
    _, pos_no_camera, look_no_camera = state(tuple(f for f in SHIFT_FACTORS if f != "camera"))
    _, _, look_room_only = state(("room",))
    assert np.array_equal(pos_all, pos_no_room) and np.array_equal(pos_all, pos_no_camera)
    assert look_all == look_no_camera == look_room_only is not None
    poses_only, _, _ = state(("poses",))
    assert {n: all_on.poses[n] for n in poses_only.objects} == poses_only.poses


def test_room_changes_the_light_and_the_plain_room_comes_back(sim):
    def head(shift, arrangement="A"):
        sim.scene_table(0, arrangement, shift=shift)
        return sim.render(("head",)).cameras["head"].rgb.astype(int)

    plain = head(())
    lit = head(("room",))
    assert np.abs(lit - plain).mean() > 8
    assert np.array_equal(head(()), plain)  # restored exactly


def test_a_groups_two_arrangements_share_their_room_and_groups_differ(sim):
    def look(group, arrangement):
        sim.scene_table(group, arrangement, shift=("room",))
        return sim._room.look

    assert look(0, "A") == look(0, "B")  # one table, one room: only the arrangement and the views change
    assert len({look(g, "A") for g in range(5)}) == 5


def test_handheld_scenes_ignore_the_shift(sim):
    sim.scene_table(3, "A")  # every factor on
    sim.scene_handheld("mug_0", "rotation3d", seed=2)
    shifted = sim.render(("head",)).cameras["head"]
    with Simulator(SimConfig(table_shift=()), catalog=sim.catalog) as plain:
        plain.scene_handheld("mug_0", "rotation3d", seed=2)
        ref = plain.render(("head",)).cameras["head"]
    assert np.array_equal(shifted.rgb, ref.rgb) and shifted.gt == ref.gt


def test_camera_frames_are_reproducible_and_noisy(sim):
    sim.scene_table(4, "B", shift=("camera",))
    sim.reset()  # seq 0: the noise of a frame is drawn from its scene and seq
    first = sim.render(("head",)).cameras["head"].rgb
    second = sim.render(("head",)).cameras["head"].rgb
    sim.reset()
    again = sim.render(("head",)).cameras["head"].rgb
    assert np.array_equal(first, again)
    diff = first.astype(int) - second.astype(int)
    assert 1.5 < diff.std() < 12  # a new frame of the still scene: new noise, no other change


def test_a_turning_head_sweeps_the_image_by_its_angular_speed(sim):
    sim.scene_table(0, "A", shift=("camera",))
    assert sim.image_sweep("head", 1 / 60) == pytest.approx((0.0, 0.0), abs=1e-6)
    fx, fy, _, _ = sim.intrinsics("head")
    sim.set_joint_targets({"neck_yaw": 0.6})
    for _ in range(4):
        sim.step()
    yaw_rate = float(sim.data.qvel[sim._world.joint_dof["neck_yaw"]])
    du, dv = sim.image_sweep("head", 1 / 60)
    assert abs(yaw_rate) > 0.5
    # the neck's yaw joint turns the head about the camera's own vertical axis
    assert abs(du) == pytest.approx(fx * abs(yaw_rate) / 60, rel=0.05)
    assert abs(dv) < 0.2 * abs(du)
    turning = sim.render(("head",)).cameras["head"].rgb
    sim.data.qvel[:] = 0.0  # the same pose, held still
    mujoco.mj_forward(sim.model, sim.data)
    assert sim.image_sweep("head", 1 / 60) == pytest.approx((0.0, 0.0), abs=1e-6)
    still = sim.render(("head",)).cameras["head"].rgb

    def grad_ratio(img):
        """Horizontal over vertical gradient energy (noise smoothed): blur spreads an edge over more pixels, which
        keeps the sum of its steps but lowers the sum of their squares."""
        g = cv2.GaussianBlur(img.astype(np.float32).mean(2), (5, 5), 1.0)
        return (np.diff(g, axis=1) ** 2).mean() / (np.diff(g, axis=0) ** 2).mean()

    # the sweep is horizontal: it smooths the image along x, not along y
    assert grad_ratio(turning) < 0.75 * grad_ratio(still)
