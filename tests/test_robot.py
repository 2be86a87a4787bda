"""r1det.robot states the joints that sim/r1.xml models: names, parts, ranges and actuator limits agree."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import pytest

from r1det.robot import HEAD_JOINTS, JOINT, JOINT_NAMES, JOINTS, TORSO_JOINTS
from r1det.sim.assets import asset_dir


@pytest.fixture(scope="module")
def mjcf() -> ET.Element:
    return ET.parse(asset_dir() / "r1.xml").getroot()


def test_the_mjcf_joint_ranges_are_the_robots(mjcf):
    joints = {j.get("name"): j for j in mjcf.find("worldbody").iter("joint")}
    assert set(joints) == set(JOINT_NAMES)
    for name, j in joints.items():
        assert tuple(float(v) for v in j.get("range").split()) == JOINT[name].range, name
        assert (j.get("type") == "slide") == JOINT[name].prismatic, name


def test_the_mjcf_actuators_command_each_joint_within_its_limits(mjcf):
    actuators = {a.get("joint"): a for a in mjcf.find("actuator")}
    assert set(actuators) == set(JOINT_NAMES)
    for name, a in actuators.items():
        assert a.get("name") == name
        lo, hi = (float(v) for v in a.get("ctrlrange").split())
        assert (lo, hi) == pytest.approx(JOINT[name].limits, abs=1e-4), name  # radians with 4 decimals


def test_the_compiled_model_has_the_robots_limits():
    model = mujoco.MjModel.from_xml_path(str(asset_dir() / "r1.xml"))
    for j in JOINTS:
        assert tuple(model.joint(j.name).range) == pytest.approx(j.limits, abs=1e-12), j.name


def test_parts_and_units():
    assert HEAD_JOINTS == ("neck_pitch", "neck_yaw")
    assert TORSO_JOINTS == ("torso_heave", "torso_roll", "torso_pitch", "torso_yaw")
    assert JOINT["torso_heave"].limits == (0.0, 0.17)  # metres
    assert JOINT["neck_pitch"].limits == pytest.approx((math.radians(-30), math.radians(50)))
