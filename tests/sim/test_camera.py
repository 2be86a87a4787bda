import numpy as np
import pytest

from r1det.sim import SimConfig, Simulator
from r1det.sim.world import TABLE_TOP_Z

# objects whose bounding-box top centre lies on a visible top surface (caps, rims, covers)
TOP_VISIBLE = ["sodacan_0", "mug_0", "bottle_0", "book_0"]


def _settle(sim, targets, seconds=2.5):
    sim.set_joint_targets(targets)
    for _ in range(int(seconds * sim.config.rate_hz)):
        sim.step()


def test_intrinsics_match_field_of_view(sim):
    for cam in ("head", "torso"):
        fx, fy, cx, cy = sim.intrinsics(cam)
        assert fx == pytest.approx(fy)
        assert (cx, cy) == (159.5, 119.5)
        assert np.degrees(2 * np.arctan(160 / fx)) == pytest.approx(58.0, abs=0.01)
    with pytest.raises(ValueError, match="unknown camera"):
        sim.intrinsics("tail")


def test_intrinsics_scale_with_resolution(catalog):
    with Simulator(SimConfig(width=640, height=480), catalog=catalog) as big:
        fx, fy, cx, cy = big.intrinsics("head")
        assert (cx, cy) == (319.5, 239.5)
        assert np.degrees(2 * np.arctan(320 / fx)) == pytest.approx(58.0, abs=0.01)
        assert big.render(("head",)).cameras["head"].rgb.shape == (480, 640, 3)


def test_eye_height_at_zero_pose(sim):
    sim.scene_table(0, "A")
    _settle(sim, {j: 0.0 for j in sim.joint_names}, 2.0)
    pos, rot = sim.camera_pose("head")
    assert pos[2] == pytest.approx(1.12, abs=0.005)
    assert rot[:, 2] == pytest.approx([1, 0, 0], abs=1e-3)  # looks forward (+x)
    _settle(sim, {"torso_heave": 0.17}, 2.5)
    assert sim.camera_pose("head")[0][2] == pytest.approx(1.29, abs=0.005)


@pytest.mark.parametrize("camera", ["head", "torso"])
@pytest.mark.parametrize("pose", [{}, {"neck_yaw": 0.15, "neck_pitch": 0.35, "torso_yaw": -0.1}])
def test_projection_lands_where_render_shows_it(sim, camera, pose):
    sim.scene_table(0, "A", objects=TOP_VISIBLE, shift=())  # upright, unoccluded, no camera noise
    if pose:
        _settle(sim, pose)
    label = sim.render_labels(camera)
    depth = sim.render((camera,)).cameras[camera].depth
    names = [i.name for i in sim.catalog.instances]
    # points on the objects' top surfaces must land on pixels showing that object
    hits = 0
    for name in TOP_VISIBLE:
        pos, _ = sim.object_pose(name)
        top = pos + [0, 0, sim._world.geometry[name].half_extents[2] - 0.003]
        (u, v), z = sim.project(camera, top[None])[0][0], sim.project(camera, top[None])[1][0]
        iu, iv = int(round(u)), int(round(v))
        if not (0 <= iu < 320 and 0 <= iv < 240):
            continue
        hits += 1
        assert label[iv, iu] == names.index(name), f"{name} projects to a pixel showing something else"
        assert depth[iv, iu] == pytest.approx(z, abs=0.02)
    assert hits >= 3
    # points on the bare table: depth at the projected pixel equals the point's depth, and no object there
    fx, fy, cx, cy = sim.intrinsics(camera)
    cam_pos, rot = sim.camera_pose(camera)
    checked = 0
    for x in np.linspace(0.36, 0.95, 7):
        for y in np.linspace(-0.4, 0.4, 7):
            p = np.array([[x, y, TABLE_TOP_Z]])
            uv, z = sim.project(camera, p)
            iu, iv = int(round(uv[0, 0])), int(round(uv[0, 1]))
            if not (2 <= iu < 318 and 2 <= iv < 238) or (label[iv - 2:iv + 3, iu - 2:iu + 3] >= 0).any():
                continue
            checked += 1
            assert depth[iv, iu] == pytest.approx(z[0], rel=0.01, abs=0.004)
            # and back: deproject the pixel centre with the rendered depth -> near the table point
            ray = np.array([(iu - cx) / fx, (iv - cy) / fy, 1.0]) * depth[iv, iu]
            world = cam_pos + rot @ ray
            assert world[2] == pytest.approx(TABLE_TOP_Z, abs=0.01)
            assert np.linalg.norm(world[:2] - p[0, :2]) < 0.01
    assert checked >= 10


def test_project_empty_points(sim):
    uv, z = sim.project("head", np.zeros((0, 3)))
    assert uv.shape == (0, 2) and z.shape == (0,)
