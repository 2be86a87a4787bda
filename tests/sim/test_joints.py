import numpy as np
import pytest

LIMITS = {
    "torso_heave": (0.0, 0.17), "torso_roll": (-np.pi / 6, np.pi / 6), "torso_pitch": (-np.pi / 6, np.pi / 6),
    "torso_yaw": (-np.pi / 3, np.pi / 3), "neck_pitch": (np.radians(-30), np.radians(50)),
    "neck_yaw": (np.radians(-80), np.radians(80)),
}


def test_joint_names_and_limits(sim):
    assert set(sim.joint_names) == set(LIMITS)
    for name, (lo, hi) in LIMITS.items():
        assert sim.joint_limits[name] == pytest.approx((lo, hi), abs=1e-4)


def test_targets_are_clamped(sim):
    out = sim.set_joint_targets({"neck_pitch": 3.0, "neck_yaw": -9.0, "torso_heave": 0.05})
    assert out["neck_pitch"] == pytest.approx(LIMITS["neck_pitch"][1])
    assert out["neck_yaw"] == pytest.approx(LIMITS["neck_yaw"][0])
    assert out["torso_heave"] == pytest.approx(0.05)
    assert sim.set_joint_targets({}) == {}


def test_bad_targets(sim):
    with pytest.raises(ValueError, match="unknown joint 'elbow'"):
        sim.set_joint_targets({"elbow": 0.1})
    with pytest.raises(ValueError, match="finite"):
        sim.set_joint_targets({"neck_yaw": float("nan")})


def test_motion_is_smooth_and_stays_within_limits(sim):
    sim.scene_table(1, "B")
    extreme = {n: (hi if k % 2 else lo) * 5 for k, (n, (lo, hi)) in enumerate(LIMITS.items())}
    extreme["torso_heave"] = 1.0
    targets = sim.set_joint_targets(extreme)
    sim.step()
    first = sim.joints()
    # one frame later the neck has moved but is far from its target: commanded motion takes time
    assert 0 < abs(first["neck_yaw"] - sim.scene.home.get("neck_yaw", 0.0)) < 0.5 * abs(targets["neck_yaw"])
    trace = []
    for _ in range(90):
        sim.step()
        trace.append(sim.joints())
    for name, (lo, hi) in LIMITS.items():
        values = np.array([t[name] for t in trace])
        assert values.min() >= lo - 1e-3 and values.max() <= hi + 1e-3, name
        assert values[-1] == pytest.approx(targets[name], abs=0.01 * (hi - lo) + 1e-3), name
    assert sim.render(("head",)).joints["neck_yaw"] == pytest.approx(targets["neck_yaw"], abs=0.02)
