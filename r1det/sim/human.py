"""The simulated person of hand-held scenes: a capsule figure whose right hand holds the object.

The torso/legs/head/left arm are one mocap body; the right upper arm, forearm and hand are three more
mocap bodies placed every frame by two-link inverse kinematics from the shoulder to the hand.
Person frame: on the floor, facing -x (towards the robot at the origin); metres.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

UPPER_ARM_M = 0.31
FOREARM_M = 0.30
HAND_RADIUS_M = 0.04
#: Right shoulder in the person frame (x forward toward the robot is -x).
SHOULDER = np.array([0.0, 0.2, 1.40])

HUMAN_BODIES = ("human_body", "human_upper_arm", "human_forearm", "human_hand")


def add_human(spec: mujoco.MjSpec, group: int) -> None:
    """Add the person's mocap bodies to ``spec`` (geoms in ``group``; colours are set per scene)."""
    kw = dict(contype=0, conaffinity=0, group=group)
    body = spec.worldbody.add_body(name="human_body", mocap=True, pos=[2, 0, 0])
    body.add_geom(name="human_torso", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.12, 0.21, 0.3],
                  pos=[0, 0, 1.15], **kw)
    body.add_geom(name="human_hips", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.11, 0.17, 0.1],
                  pos=[0, 0, 0.88], **kw)
    for side, name in ((1, "r"), (-1, "l")):
        body.add_geom(name=f"human_leg_{name}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.075, 0, 0],
                      fromto=[0, side * 0.09, 0.07, 0, side * 0.09, 0.85], **kw)
        body.add_geom(name=f"human_shoe_{name}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.13, 0.055, 0.035],
                      pos=[-0.05, side * 0.09, 0.035], **kw)
    body.add_geom(name="human_neck", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.05, 0.06, 0],
                  pos=[0, 0, 1.47], **kw)
    body.add_geom(name="human_head", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.1, 0.085, 0.115],
                  pos=[0, 0, 1.62], **kw)
    body.add_geom(name="human_hair", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.105, 0.09, 0.08],
                  pos=[0.02, 0, 1.68], **kw)
    body.add_geom(name="human_arm_l", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.045, 0, 0],
                  fromto=[0, -0.24, 1.38, 0.02, -0.27, 0.85], **kw)
    body.add_geom(name="human_hand_l", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.045, 0, 0],
                  pos=[0.02, -0.27, 0.8], **kw)
    for name, length, radius in (("human_upper_arm", UPPER_ARM_M, 0.047), ("human_forearm", FOREARM_M, 0.04)):
        link = spec.worldbody.add_body(name=name, mocap=True, pos=[2, 0, 0])
        link.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0, 0],
                      fromto=[0, 0, -length / 2, 0, 0, length / 2], **kw)
    hand = spec.worldbody.add_body(name="human_hand", mocap=True, pos=[2, 0, 0])
    hand.add_geom(name="human_hand", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                  size=[HAND_RADIUS_M, HAND_RADIUS_M * 0.8, HAND_RADIUS_M * 1.2], **kw)


@dataclass(frozen=True)
class ArmPose:
    """World poses of the arm links: (position [3], quaternion wxyz [4]) each."""

    upper: tuple[np.ndarray, np.ndarray]
    fore: tuple[np.ndarray, np.ndarray]
    hand: np.ndarray


def paint_human(model: mujoco.MjModel, geoms: Iterable[int], rng: np.random.Generator) -> None:
    """Random clothes, skin and hair colours for the person's ``geoms`` (geom ids of ``model``)."""
    skins = [(0.96, 0.80, 0.69), (0.87, 0.67, 0.52), (0.64, 0.45, 0.33), (0.42, 0.29, 0.2)]
    shirt = rng.uniform(0.1, 0.9, 3)
    trousers = rng.uniform(0.05, 0.4, 3)
    skin = skins[int(rng.integers(0, len(skins)))]
    hair = rng.uniform(0.05, 0.5) * np.array([1.0, 0.8, 0.6])
    colours = {"human_torso": shirt, "human_arm_l": shirt, "human_upper_arm": shirt,
               "human_hips": trousers, "human_leg_r": trousers, "human_leg_l": trousers,
               "human_shoe_r": (0.1, 0.1, 0.1), "human_shoe_l": (0.1, 0.1, 0.1),
               "human_hair": hair}
    for gid in geoms:
        model.geom_rgba[gid, :3] = colours.get(model.geom(gid).name, skin)
        model.geom_rgba[gid, 3] = 1.0


def _link(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a capsule body whose local z axis runs from ``a`` to ``b`` (midpoint, quaternion)."""
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, (b - a) / max(np.linalg.norm(b - a), 1e-9))
    return (a + b) / 2, q


def arm_ik(shoulder: np.ndarray, hand: np.ndarray) -> ArmPose:
    """Two-link arm from ``shoulder`` to ``hand`` (world, metres) with the elbow bent down and outward.

    A hand beyond reach is pulled back onto the reachable sphere (the arm is then straight).
    """
    v = hand - shoulder
    d_raw = float(np.linalg.norm(v))
    u = v / max(d_raw, 1e-9)
    d = float(np.clip(d_raw, 0.12, UPPER_ARM_M + FOREARM_M - 1e-4))
    hand = shoulder + u * d
    a = (UPPER_ARM_M**2 - FOREARM_M**2 + d**2) / (2 * d)
    h = np.sqrt(max(UPPER_ARM_M**2 - a**2, 0.0))
    pole = np.array([0.3, 0.6, -1.0])  # elbow goes down, outward (+y) and a little back (+x)
    pole = pole - u * float(pole @ u)
    pole /= max(np.linalg.norm(pole), 1e-9)
    elbow = shoulder + u * a + pole * h
    return ArmPose(upper=_link(shoulder, elbow), fore=_link(elbow, hand), hand=hand)


def pose_person(data: mujoco.MjData, mocap: Mapping[str, int], base: np.ndarray, object_pos: np.ndarray,
                object_quat: np.ndarray, half_extents: Sequence[float]) -> None:
    """Place the person's mocap bodies (``mocap``: body name -> mocap index) standing at ``base`` [3] (metres),
    the right hand holding the object at ``object_pos`` [3] / ``object_quat`` [4] of box ``half_extents``
    from behind and below, staying farther from the robot than the object."""
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, object_quat)
    half = np.abs(r.reshape(3, 3)) @ np.asarray(half_extents)
    hand = object_pos + np.array([0.5 * half[0] + HAND_RADIUS_M + 0.004, 0.0, -0.35 * half[2]])
    data.mocap_pos[mocap["human_body"]] = base
    data.mocap_quat[mocap["human_body"]] = (1, 0, 0, 0)
    arm = arm_ik(base + SHOULDER, hand)
    data.mocap_pos[mocap["human_upper_arm"]], data.mocap_quat[mocap["human_upper_arm"]] = arm.upper
    data.mocap_pos[mocap["human_forearm"]], data.mocap_quat[mocap["human_forearm"]] = arm.fore
    data.mocap_pos[mocap["human_hand"]] = arm.hand
