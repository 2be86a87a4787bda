import numpy as np
import pytest

from r1det.sim import MOTIONS


def _quat_angle(a, b):
    return 2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))


HELD = ["mug_0", "book_1", "badge_2", "flower_3", "toy_4", "bottle_5", "phone_6", "sprayer_7",
        "sodacan_8", "wallet_9", "cup_10"]


@pytest.mark.parametrize("k, name", list(enumerate(HELD)))
def test_held_object_is_closest_to_head_camera(sim, k, name):
    motion = MOTIONS[k % len(MOTIONS)]
    sim.scene_handheld(name, motion, seed=k)
    names = [i.name for i in sim.catalog.instances]
    for t in range(4):
        frame = sim.render(("head",))
        label = sim.render_labels("head")
        depth = frame.cameras["head"].depth
        d = np.where(depth > 0, depth, np.inf)
        iy, ix = np.unravel_index(np.argmin(d), d.shape)
        assert label[iy, ix] == names.index(name), f"{name}/{motion} t={t}: closest pixel is not the object"
        assert 0.25 < d[iy, ix] < 1.0
        assert [b.label for b in frame.cameras["head"].gt] == [name]
        # only the object is labelled: the hand and arm are not part of the box
        assert set(np.unique(label)) == {-1, names.index(name)}
        for _ in range(12):
            sim.step()


@pytest.mark.parametrize("motion", MOTIONS)
def test_thin_held_objects_stay_in_front_of_the_hand(sim, motion):
    """Badges and phones are a few mm thick: the hand behind them must never poke out in front."""
    names = [i.name for i in sim.catalog.instances]
    for name, stride in (("badge_11", 5), ("phone_2", 15)):
        sim.scene_handheld(name, motion, seed=1)
        for _ in range(120 // stride):
            for _ in range(stride):
                sim.step()
            depth = sim.render(("head",)).cameras["head"].depth
            d = np.where(depth > 0, depth, np.inf)
            iy, ix = np.unravel_index(np.argmin(d), d.shape)
            assert sim.render_labels("head")[iy, ix] == names.index(name), (name, motion)


def test_person_distance(sim):
    for seed in range(4):
        sim.scene_handheld("mug_0", "scale", seed=seed)
        body = sim.data.mocap_pos[sim._world.human_mocap["human_body"]]
        assert 0.8 <= body[0] <= 1.0
        obj, _ = sim.object_pose("mug_0")
        assert 0.45 <= obj[0] <= 0.75


@pytest.mark.parametrize("motion", MOTIONS)
def test_handheld_motion_moves_the_object(sim, motion):
    sim.scene_handheld("sodacan_1", motion, seed=3)
    poses, boxes = [], []
    for _ in range(45):  # 1.5 s
        poses.append(sim.object_pose("sodacan_1"))
        boxes.append(sim.render(("head",)).cameras["head"].gt[0].box)
        sim.step()
    pos = np.array([p for p, _ in poses])
    turn = max(_quat_angle(poses[0][1], q) for _, q in poses)
    travel = np.ptp(pos, axis=0)
    if motion in ("rotation2d", "rotation3d", "mixed"):
        assert turn > np.radians(25)
    if motion == "scale":
        assert travel[0] > 0.05 and turn < np.radians(5)
    if motion == "translation":
        assert max(travel[1], travel[2]) > 0.05 and turn < np.radians(5)
    if motion.startswith("rotation"):
        assert travel.max() < 0.02  # rotates in place (tremor only)
    assert np.ptp(np.array(boxes), axis=0).max() > 3  # the image changes too


def test_plain_table_objects_visible_in_both_cameras(sim):
    """The table without its shift (docs/sim.md): every object in view of both cameras at the home pose."""
    for g, group in enumerate(sim.catalog.groups):
        layouts = {}
        for arrangement in "AB":
            sim.scene_table(g, arrangement, shift=())
            frame = sim.render(("head", "torso"))
            want = sorted(i.name for i in group)
            for cam in ("head", "torso"):
                assert [b.label for b in frame.cameras[cam].gt] == want, (g, arrangement, cam)
            layouts[arrangement] = np.array([sim.object_pose(n)[0] for n in want])
        assert np.abs(layouts["A"] - layouts["B"]).max() > 0.05  # arrangements differ


def test_table_scene_with_pretrain_objects_and_switching(sim):
    names = [i.name for i in sim.catalog.pretrain[:6]]
    sim.scene_table(0, "A", objects=names)
    assert sorted(b.label for b in sim.render(("head",)).cameras["head"].gt) == sorted(names)
    sim.scene_handheld(names[0], "rotation2d")
    assert [b.label for b in sim.render(("head", "torso")).cameras["head"].gt] == [names[0]]
    sim.scene_table(1, "A")
    shown = {b.label for b in sim.render(("head",)).cameras["head"].gt}
    assert shown == {i.name for i in sim.catalog.groups[1]}


def test_bad_scene_arguments(sim):
    with pytest.raises(KeyError, match="unknown object"):
        sim.scene_handheld("unicorn_1")
    with pytest.raises(ValueError, match="unknown motion"):
        sim.scene_handheld("mug_0", "wobble")
    with pytest.raises(ValueError, match="arrangement"):
        sim.scene_table(0, "C")
    with pytest.raises(ValueError, match="group must be"):
        sim.scene_table(7, "A")
    with pytest.raises(ValueError, match="distinct catalog names"):
        sim.scene_table(0, "A", objects=[])
    with pytest.raises(KeyError, match="unknown object"):
        sim.scene_table(0, "A", objects=["mug_0", "unicorn_1"])
    with pytest.raises(ValueError, match="non-negative"):
        sim.scene_table(0, "A", seed=-3)


def test_frames_have_stamps_and_reset_restarts(sim):
    sim.scene_handheld("mug_0", "translation")
    pose0 = sim.object_pose("mug_0")[0]
    f0 = sim.render()
    sim.step()
    f1 = sim.render()
    assert f1.seq == f0.seq + 1
    assert f1.stamp == pytest.approx(f0.stamp + 1 / sim.config.rate_hz, abs=1e-6)
    assert np.linalg.norm(sim.object_pose("mug_0")[0] - pose0) > 1e-4
    for _ in range(20):
        sim.step()
    sim.reset()
    assert sim.data.time == 0.0
    assert sim.object_pose("mug_0")[0] == pytest.approx(pose0)
    frame = sim.render(("head", "torso"))
    rgb = frame.cameras["torso"].rgb
    assert rgb.dtype == np.uint8 and rgb.shape == (240, 320, 3)
    assert frame.cameras["head"].depth.dtype == np.float32
    with pytest.raises(ValueError, match="unknown camera"):
        sim.render(("tail",))


def test_set_rate_changes_the_frame_period(sim):
    sim.scene_table(0, "A")
    try:
        sim.set_rate(10.0)
        t0 = sim.data.time
        sim.step()
        assert sim.data.time - t0 == pytest.approx(0.1, abs=1e-9)
        with pytest.raises(ValueError, match="rate_hz"):
            sim.set_rate(0.0)
    finally:
        sim.set_rate(30.0)
    t0 = sim.data.time
    sim.step()
    assert sim.data.time - t0 == pytest.approx(1 / 30, abs=1e-9)


def test_render_from_another_thread(sim):
    from concurrent.futures import ThreadPoolExecutor

    sim.scene_table(3, "A", shift=())  # without the camera factor, whose noise differs from frame to frame
    here = sim.render(("head",)).cameras["head"]
    with ThreadPoolExecutor(1) as pool:
        there = pool.submit(lambda: sim.render(("head",)).cameras["head"]).result()
    assert np.array_equal(here.rgb, there.rgb)
    assert [b.box for b in here.gt] == [b.box for b in there.gt]
    assert sim.render(("head",)).cameras["head"].gt == here.gt  # and back on this thread
