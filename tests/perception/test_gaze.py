"""Gaze geometry: pixel offset → angle correction, dead band, step cap, limits, scan, box choice, the
pose history by frame seq; and the sign conventions checked against the MuJoCo head camera."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from r1det.boxes import centre as box_centre
from r1det.perception.gaze import (
    GazeConfig,
    HeadPose,
    PoseHistory,
    clamp_pose,
    focal_from_hfov,
    pick_box,
    pixel_to_angle_error,
    scan_pose,
    servo_target,
)

CFG = GazeConfig()
CX, CY = 159.5, 119.5


def test_focal_from_58_degree_fov():
    f = focal_from_hfov(320, 58.0)
    assert f == pytest.approx(160 / math.tan(math.radians(29)))
    assert 285 < f < 292  # the simulator's head camera: 288.6 px at 320×240
    assert focal_from_hfov(640, 58.0) == pytest.approx(2 * f)
    assert GazeConfig(fx=500.0).focal == 500.0
    with pytest.raises(ValueError, match="hfov_deg"):
        focal_from_hfov(320, 180.0)


def test_pixel_offset_to_angle_error():
    assert pixel_to_angle_error(CX, CY, CFG) == HeadPose(0.0, -0.0)
    f = CFG.focal
    right = pixel_to_angle_error(CX + f, CY, CFG)  # 45° right of the axis
    assert right.yaw == pytest.approx(-math.pi / 4) and right.pitch == pytest.approx(0.0)
    below = pixel_to_angle_error(CX, CY + 50, CFG)
    assert below.pitch == pytest.approx(math.atan(50 / f)) and below.yaw == pytest.approx(0.0)
    # left and above are the mirror images
    left_up = pixel_to_angle_error(CX - 30, CY - 20, CFG)
    assert left_up.yaw > 0 and left_up.pitch < 0


def test_servo_target_is_proportional_and_has_a_dead_band():
    pose = HeadPose(0.1, -0.2)
    assert servo_target(CX + 2, CY - 2, pose, CFG) is None  # < 1.5° off: no command
    u = CX + 40
    t = servo_target(u, CY, pose, CFG)
    err = math.atan(40 / CFG.focal)
    assert t.yaw == pytest.approx(pose.yaw - CFG.gain * err)
    assert t.pitch == pytest.approx(pose.pitch)
    assert servo_target(u, CY, pose, GazeConfig(dead_band_deg=10.0)) is None


def test_servo_step_is_capped_and_clamped_to_the_neck_limits():
    far = servo_target(319, 239, HeadPose(0.0, 0.0), GazeConfig(gain=1.0, max_step_deg=5.0))
    assert far.yaw == pytest.approx(-math.radians(5)) and far.pitch == pytest.approx(math.radians(5))
    at_limit = servo_target(0, CY, HeadPose(0.0, math.radians(79)), GazeConfig(gain=1.0))
    assert at_limit.yaw == pytest.approx(math.radians(80))  # cannot look further left than +80°
    down = servo_target(CX, 239, HeadPose(math.radians(49), 0.0), GazeConfig(gain=1.0))
    assert down.pitch == pytest.approx(math.radians(50))
    c = clamp_pose(HeadPose(-2.0, -3.0), CFG)
    assert c == HeadPose(pytest.approx(math.radians(-30)), pytest.approx(math.radians(-80)))


def test_scan_starts_at_home_and_stays_within_amplitude_and_limits():
    home = HeadPose(0.2, 0.1)
    start = scan_pose(0.0, home, CFG)
    assert start.distance(home) < 1e-12
    poses = [scan_pose(t, home, CFG, yaw_amplitude_deg=40, period_s=16) for t in np.linspace(0, 16, 161)]
    yaws = np.array([p.yaw for p in poses])
    assert yaws.max() == pytest.approx(home.yaw + math.radians(40), abs=1e-3)
    assert yaws.min() == pytest.approx(home.yaw - math.radians(40), abs=1e-3)
    wide = [scan_pose(t, HeadPose(0.0, 1.3), CFG, yaw_amplitude_deg=40) for t in np.linspace(0, 16, 50)]
    assert max(p.yaw for p in wide) <= math.radians(80) + 1e-12
    with pytest.raises(ValueError, match="period_s"):
        scan_pose(0.0, home, CFG, period_s=0)


def test_pick_box_by_score_and_label_and_empty():
    boxes = np.array([[0, 0, 10, 10], [20, 20, 40, 40], [50, 50, 60, 60]], np.float32)
    scores = np.array([0.3, 0.9, 0.5], np.float32)
    labels = ["mug", "cup", "mug"]
    assert pick_box(boxes, scores, labels) == 1
    assert pick_box(boxes, scores, labels, "mug") == 2
    assert pick_box(boxes, scores, labels, "book") is None
    assert pick_box(np.zeros((0, 4)), np.zeros(0), [], None) is None  # no boxes
    with pytest.raises(ValueError, match="as many boxes"):
        pick_box(boxes, scores[:2], labels)
    assert box_centre((10, 20, 30, 60)) == (20.0, 40.0)


def test_config_rejects_bad_values():
    for bad in ({"gain": 0.0}, {"gain": 1.5}, {"width": 0}, {"fx": -1.0}, {"hfov_deg": 5.0},
                {"pitch_limits_deg": (10.0, -10.0)}, {"max_step_deg": 0.0}):
        with pytest.raises(ValueError):
            GazeConfig(**bad)


def test_sign_conventions_match_the_simulated_head():
    """Turning the neck left (yaw +) moves the object right in the image; the servo turns it back."""
    from r1det.sim import SimConfig, Simulator

    sim = Simulator(SimConfig(width=320, height=240))
    try:
        info = sim.scene_handheld("mug_10", "rotation2d")
        home = HeadPose(info.home["neck_pitch"], info.home["neck_yaw"])

        def look(pose: HeadPose) -> tuple[HeadPose, tuple[float, float]]:
            sim.set_joint_targets(pose.as_joints())
            for _ in range(45):
                sim.step()
            j = sim.joints()
            gt = sim.render(cameras=("head",)).cameras["head"].gt
            assert len(gt) == 1
            return HeadPose(j["neck_pitch"], j["neck_yaw"]), box_centre(gt[0].box)

        p0, (u0, v0) = look(home)
        p1, (u1, v1) = look(HeadPose(home.pitch + 0.15, home.yaw + 0.2))
        assert u1 > u0 + 30 and v1 < v0 - 20  # looked left and down: object right and up
        step = servo_target(u1, v1, p1, GazeConfig(gain=1.0, max_step_deg=30))
        assert step.yaw < p1.yaw and step.pitch < p1.pitch  # back toward the object
        p2, (u2, v2) = look(step)
        assert math.hypot(u2 - CX, v2 - CY) < 0.5 * math.hypot(u1 - CX, v1 - CY)
    finally:
        sim.close()


@given(u=st.floats(0, 319), v=st.floats(0, 239), pitch=st.floats(-1.0, 1.5), yaw=st.floats(-2.0, 2.0))
def test_servo_targets_stay_in_the_limits_and_turn_toward_the_pixel(u, v, pitch, yaw):
    pose = clamp_pose(HeadPose(pitch, yaw), CFG)
    t = servo_target(u, v, pose, CFG)
    if t is None:
        err = pixel_to_angle_error(u, v, CFG)
        assert max(abs(err.pitch), abs(err.yaw)) < math.radians(CFG.dead_band_deg)
        return
    assert clamp_pose(t, CFG) == t
    # never away from the pixel: yaw down when it is right of centre, pitch up when it is below
    assert (t.yaw - pose.yaw) * (u - CX) <= 1e-12
    assert (t.pitch - pose.pitch) * (v - CY) >= -1e-12
    assert t.distance(pose) <= math.radians(CFG.max_step_deg) + 1e-12


def test_pose_history_gives_each_box_the_pose_of_its_frame():
    poses = PoseHistory(("blob", "dets"), capacity=5)
    assert poses.pose_of("blob", 0) is None  # no pose read yet
    for seq in range(1, 9):
        poses.add(seq, HeadPose(0.0, seq / 100))
    assert poses.latest == HeadPose(0.0, 0.08)
    assert poses.pose_of("blob", 7) == HeadPose(0.0, 0.07)
    # the detector lags the blob: its own join still has frame 5, which the blob's pair at 7 skipped
    assert poses.pose_of("dets", 5) == HeadPose(0.0, 0.05)
    assert poses.pose_of("blob", 5) == HeadPose(0.0, 0.08)  # gone for the blob (too old): the latest pose
    assert poses.pose_of("blob", 9) == HeadPose(0.0, 0.08)  # not read yet: the latest pose ...
    poses.add(9, HeadPose(0.0, 0.09))                        # ... and its pose pairs with the waiting box
    assert poses.pose_of("blob", 10) == HeadPose(0.0, 0.09)
    s = poses.stats()
    assert s["blob"]["latest_used"] == 4 and s["dets"]["latest_used"] == 0
    assert s["blob"]["join"]["matched"] == 2 and s["blob"]["join"]["streams"]["box"]["too_old"] == 1
    dets_poses = s["dets"]["join"]["streams"]["pose"]
    # 1-3 evicted, 4 skipped by the pair at 5
    assert dets_poses["evicted"] == 3 and dets_poses["skipped"] == 1 and dets_poses["pending"] == 4


def test_config_for_another_image_size():
    big = CFG.for_image((640, 480))
    assert (big.width, big.height) == (640, 480) and big.focal == pytest.approx(2 * CFG.focal)
    assert pixel_to_angle_error(319.5, 239.5, big) == HeadPose(0.0, -0.0)  # the centre of 640x480
    # the same angle at both sizes: 50 px at 320 wide is 100 px at 640 wide
    small, large = pixel_to_angle_error(CX + 50, CY, CFG), pixel_to_angle_error(319.5 + 100, 239.5, big)
    assert small.yaw == pytest.approx(large.yaw)
    assert CFG.for_image(None) is CFG and CFG.for_image((320, 240)) is CFG
    assert GazeConfig(fx=300.0).for_image((640, 480)).focal == 600.0
