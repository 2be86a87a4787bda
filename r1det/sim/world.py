"""Assemble the one MuJoCo model used for every scene.

``sim/world.xml`` (robot, both rooms, lights, table) is loaded with ``MjSpec``; the code adds what needs
procedural textures or catalog data: wall posters, the person and *every* catalog object (hidden in
geom group 5, parked under the floor). The model is compiled once per catalog; a scene switch only
changes geom groups, mocap poses, light switches and colours, so it costs microseconds instead of a
recompile and a GPU texture upload (see docs/sim.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from r1det.robot import CAMERAS, JOINT_NAMES, JOINTS

from .assets import asset_dir
from .catalog import Catalog
from .config import SimConfig
from .human import HUMAN_BODIES, add_human
from .meshes import box
from .objects import ObjectGeometry, add_object
from .textures import put_text_fit

HANDHELD_GROUP = 1
TABLE_GROUP = 2
#: Height of the table top above the floor (metres); must match tt_table_top in world.xml.
TABLE_TOP_Z = 0.72

# Posters: (name, group, centre xyz, wall normal pointing into the room, half width, half height).
_POSTERS = (
    ("hh_poster_a", HANDHELD_GROUP, (3.24, 0.9, 1.45), (-1, 0, 0), 0.35, 0.45),
    ("hh_poster_b", HANDHELD_GROUP, (3.24, -1.9, 1.6), (-1, 0, 0), 0.4, 0.3),
    ("hh_poster_c", HANDHELD_GROUP, (1.0, 2.54, 1.5), (0, -1, 0), 0.45, 0.35),
    ("hh_poster_d", HANDHELD_GROUP, (1.2, -2.54, 1.4), (0, 1, 0), 0.3, 0.4),
    ("tt_poster_a", TABLE_GROUP, (2.34, -0.3, 1.5), (-1, 0, 0), 0.55, 0.35),
    ("tt_poster_b", TABLE_GROUP, (1.2, 1.94, 1.4), (0, -1, 0), 0.35, 0.45),
)


def _poster_image(rng: np.random.Generator, w: int, h: int, title: str) -> np.ndarray:
    """Abstract poster: coloured background, random shapes, a title (uint8 [h, w, 3] RGB)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = rng.integers(30, 230, 3)
    for _ in range(int(rng.integers(4, 10))):
        col = tuple(int(v) for v in rng.integers(0, 256, 3))
        if rng.uniform() < 0.5:
            cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(8, w // 3)), col, -1)
        else:
            x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
            cv2.rectangle(img, (x, y), (x + int(rng.integers(10, w // 2)), y + int(rng.integers(10, h // 2))), col, -1)
    cv2.rectangle(img, (0, int(h * 0.78)), (w, h), (245, 245, 240), -1)
    put_text_fit(img, title, (w // 2, int(h * 0.85)), int(w * 0.8), int(h * 0.09), (20, 20, 20))
    return img


def _facing_quat(normal: tuple[float, float, float]) -> list[float]:
    """Quaternion turning a mesh's decorated +z face toward ``normal`` (horizontal), local +y up."""
    z = np.asarray(normal, float)
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.stack([x, y, z], 1).ravel())
    return q.tolist()


def _add_posters(spec: mujoco.MjSpec, seed: int) -> None:
    titles = ("WELCOME", "R1 LAB", "OPEN DAY", "ROBOTICS", "SAFETY FIRST", "MEETING 3PM")
    for k, (name, group, pos, normal, hw, hh) in enumerate(_POSTERS):
        rng = np.random.default_rng([seed, 99, k])
        img = _poster_image(rng, 128, 160, titles[k % len(titles)])
        tex = spec.add_texture(name=f"tex_{name}", type=mujoco.mjtTexture.mjTEXTURE_2D, width=128, height=160,
                               nchannel=3)
        tex.data = img.tobytes()
        mat = spec.add_material(name=f"mat_{name}")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        m = box(hw, hh / 0.875, 0.004)  # decorated area is 7/8 of the texture height
        mesh = spec.add_mesh(name=f"mesh_{name}")
        mesh.uservert, mesh.userface = m.vert.ravel().tolist(), m.face.ravel().tolist()
        mesh.usertexcoord, mesh.userfacetexcoord = m.uv.ravel().tolist(), m.face_uv.ravel().tolist()
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=mat.name,
                                pos=list(pos), quat=_facing_quat(normal), contype=0, conaffinity=0, group=group)


@dataclass
class World:
    """The compiled model and the ids the simulator needs.

    Attributes:
        model: compiled model (all scenes).
        geometry: instance name -> its bounding box.
        object_body: instance name -> mocap index (row of ``data.mocap_pos``).
        object_geoms: instance name -> int array of its geom ids.
        object_corners: instance name -> float [8 * n_geoms, 3] corners of its geoms' bounding boxes in the
            object's frame (metres): where the object really reaches, which ``geometry``'s symmetric box only
            bounds (a mug's handle is on one side only).
        geom_instance: int32 [ngeom] instance index (position in ``instance_names``) or -1.
        instance_names: names of all catalog instances, in catalog order.
        human_mocap: body name of the person -> mocap index.
        human_geoms: geom ids of the person (for colours).
        joint_qpos, joint_dof: joint name -> qpos / dof address; actuator: joint name -> actuator id.
        joint_limits: joint name -> (lo, hi).
        camera_id: camera name -> id.
        lights: "handheld" / "table" -> light ids.
    """

    model: mujoco.MjModel
    geometry: dict[str, ObjectGeometry]
    object_body: dict[str, int]
    object_geoms: dict[str, np.ndarray]
    object_corners: dict[str, np.ndarray]
    geom_instance: np.ndarray
    instance_names: list[str]
    human_mocap: dict[str, int]
    human_geoms: np.ndarray
    joint_qpos: dict[str, int]
    joint_dof: dict[str, int]
    actuator: dict[str, int]
    joint_limits: dict[str, tuple[float, float]]
    camera_id: dict[str, int]
    lights: dict[str, np.ndarray]


def fovy_deg(cfg: SimConfig) -> float:
    """Vertical field of view (degrees) giving ``cfg.hfov_deg`` horizontally at ``cfg``'s aspect ratio."""
    return float(np.degrees(2 * np.arctan(np.tan(np.radians(cfg.hfov_deg) / 2) * cfg.height / cfg.width)))


_UNIT_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)


def _geom_corners(model: mujoco.MjModel, gids: np.ndarray) -> np.ndarray:
    """Corners float [8 * len(gids), 3] of the geoms' bounding boxes (``geom_aabb``) in their body's frame."""
    out = []
    for g in gids:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        local = model.geom_aabb[g, :3] + model.geom_aabb[g, 3:] * _UNIT_CORNERS
        out.append(model.geom_pos[g] + local @ rot.reshape(3, 3).T)
    return np.vstack(out)


def build_world(catalog: Catalog, cfg: SimConfig) -> World:
    """Load ``sim/world.xml``, add posters, the person and all catalog objects, compile."""
    spec = mujoco.MjSpec.from_file(str(asset_dir() / "world.xml"))
    spec.visual.global_.offwidth = max(cfg.width, 640)
    spec.visual.global_.offheight = max(cfg.height, 480)
    spec.visual.quality.offsamples = cfg.msaa_samples
    # coarser tessellation of primitives: vertex work dominates software rendering of this scene
    spec.visual.quality.numslices = 12
    spec.visual.quality.numstacks = 8
    spec.visual.quality.numquads = 1
    spec.visual.quality.shadowsize = 2048 if cfg.shadows else 0
    for light in spec.lights:
        light.castshadow = cfg.shadows
    for cam in spec.cameras:
        cam.fovy = fovy_deg(cfg)
    _add_posters(spec, catalog.seed)
    add_human(spec, HANDHELD_GROUP)
    geometry = {inst.name: add_object(spec, inst) for inst in catalog.instances}
    model = spec.compile()
    # clip planes are given relative to the model extent
    model.vis.map.znear = cfg.near_m / model.stat.extent
    model.vis.map.zfar = cfg.far_m / model.stat.extent

    names = [inst.name for inst in catalog.instances]
    geom_instance = np.full(model.ngeom, -1, np.int32)
    object_geoms, object_body = {}, {}
    for k, name in enumerate(names):
        bid = model.body(f"obj_{name}").id
        gids = np.flatnonzero(model.geom_bodyid == bid)
        geom_instance[gids] = k
        object_geoms[name] = gids
        object_body[name] = int(model.body_mocapid[bid])
    human_ids = [model.body(n).id for n in HUMAN_BODIES]
    human_geoms = np.flatnonzero(np.isin(model.geom_bodyid, human_ids))
    light_names = [model.light(i).name for i in range(model.nlight)]
    lights = {
        "handheld": np.array([i for i, n in enumerate(light_names) if n.startswith("hh_")], np.int32),
        "table": np.array([i for i, n in enumerate(light_names) if n.startswith("tt_")], np.int32),
    }
    return World(
        model=model, geometry=geometry, object_body=object_body, object_geoms=object_geoms,
        object_corners={n: _geom_corners(model, g) for n, g in object_geoms.items()},
        geom_instance=geom_instance, instance_names=names,
        human_mocap={n: int(model.body_mocapid[model.body(n).id]) for n in HUMAN_BODIES},
        human_geoms=human_geoms,
        joint_qpos={j: int(model.joint(j).qposadr[0]) for j in JOINT_NAMES},
        joint_dof={j: int(model.joint(j).dofadr[0]) for j in JOINT_NAMES},
        actuator={j: model.actuator(j).id for j in JOINT_NAMES},
        joint_limits={j.name: j.limits for j in JOINTS},  # r1.xml's ranges (tests/test_robot.py)
        camera_id={c: model.camera(c).id for c in CAMERAS},
        lights=lights,
    )
