"""The simulator: R1 in a room with a person showing an object (hand-held scenes) or at a table (table-top)."""
from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from r1det.robot import CAMERAS, JOINT_NAMES

from .camera_effects import CameraEffects
from .catalog import Catalog
from .config import SimConfig
from .frame import CameraFrame, SimFrame
from .gt import boxes_from_labels
from .human import paint_human, pose_person
from .motion import MOTIONS, HandheldMotion
from .objects import FLAT_CATEGORIES, HIDDEN_GROUP
from .render import CameraRenderer
from .room import RoomLooks, draw_room_look
from .shift import check_factors, neck_pitch_for, pick_distractors
from .table_placement import mat2quat, place_on_table
from .world import HANDHELD_GROUP, TABLE_GROUP, build_world

#: Geom group of the catalog objects shown in the current scene.
SHOWN_GROUP = 3
#: Default head pose for table-top scenes: looks down at the table centre (radians).
TABLE_NECK_PITCH = 0.48
_PARK = np.array([0.0, 0.0, -20.0])
_HEAD_CAM_OFFSET = np.array([0.1, 0.0, 0.1])  # head camera relative to the neck pivot at zero pose
_NECK_PIVOT_Z = 1.02
_R_FLAT_SHOW = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # face (+z) -> robot, +y up


@dataclass
class SceneInfo:
    """What the current scene is (for status replies and logs).

    Attributes:
        kind: "handheld" or "table".
        objects: names of the catalog objects shown.
        motion: hand-held motion name ("" for table scenes).
        group: test group of a table scene (None for hand-held or an explicit object list).
        arrangement: "A"/"B" for table scenes, "" otherwise.
        seed: the scene seed.
        home: joint targets the scene started with (joints not named start at 0).
        shift: the table shift's factors that are on (``()`` for hand-held scenes).
        distractors: other catalog objects on the table (clutter factor); they get no ground-truth box.
        poses: object name -> its resting pose on the table ("upright", "side", "upside_down",
            "face_up", "face_down").
    """

    kind: str
    objects: list[str]
    motion: str = ""
    group: int | None = None
    arrangement: str = ""
    seed: int = 0
    home: dict[str, float] = field(default_factory=dict)
    shift: tuple[str, ...] = ()
    distractors: list[str] = field(default_factory=list)
    poses: dict[str, str] = field(default_factory=dict)


class Simulator:
    """MuJoCo world of R1, the catalog objects, a person and two rooms.

    The model is compiled once (all catalog objects included, hidden); ``scene_*`` calls only move,
    show and hide bodies. One offscreen renderer serves both cameras (same size).

    Args:
        config: settings; default ``SimConfig()``.
        catalog: object catalog; default ``Catalog(config.catalog_seed)``.
    """

    def __init__(self, config: SimConfig | None = None, catalog: Catalog | None = None) -> None:
        self.config = config or SimConfig()
        self.catalog = catalog if catalog is not None else Catalog(self.config.catalog_seed)
        self._world = build_world(self.catalog, self.config)
        self.model = self._world.model
        self.data = mujoco.MjData(self.model)
        self._renderer = CameraRenderer(self.model, self.config.width, self.config.height)
        self._renderer.shadows = self.config.shadows
        self._option = mujoco.MjvOption()
        self._base_timestep = float(self.model.opt.timestep)
        self.set_rate(self.config.rate_hz)
        self._seq = 0
        self._t_scene = 0.0
        self._motion: HandheldMotion | None = None
        self._held: str | None = None
        self._shown: list[str] = []
        self._room = RoomLooks(self.model)
        self._effects = {cam: CameraEffects() for cam in CAMERAS}
        self._hide_boxes: frozenset[str] = frozenset()
        self._scene_key: tuple[int, ...] = ()
        self.scene: SceneInfo = SceneInfo(kind="table", objects=[])
        self._last_call: tuple = ()
        self.scene_table(0, "A")

    def set_rate(self, rate_hz: float) -> None:
        """Change the frame rate: ``step()`` then advances ``1 / rate_hz`` seconds.

        Raises:
            ValueError: outside 1..500 frames per second.
        """
        self.config = replace(self.config, rate_hz=float(rate_hz))  # validates
        # a whole number of physics steps (about 2 ms each) per frame, so stamps advance by exactly 1 / rate_hz
        self._n_sub = max(1, int(np.ceil(1.0 / (self.config.rate_hz * self._base_timestep) - 1e-9)))
        self.model.opt.timestep = 1.0 / (self.config.rate_hz * self._n_sub)

    # ------------------------------------------------------------------ robot
    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names (torso_heave in metres, the others in radians)."""
        return JOINT_NAMES

    @property
    def joint_limits(self) -> dict[str, tuple[float, float]]:
        """Joint name -> (lower, upper) limit."""
        return dict(self._world.joint_limits)

    def joints(self) -> dict[str, float]:
        """Current joint positions."""
        return {j: float(self.data.qpos[a]) for j, a in self._world.joint_qpos.items()}

    def set_joint_targets(self, targets: Mapping[str, float]) -> dict[str, float]:
        """Command position targets; the actuators move the joints there smoothly.

        Args:
            targets: joint name -> target (metres / radians); joints not named keep their targets.

        Returns:
            the targets actually applied, clamped to the joint limits.

        Raises:
            ValueError: for an unknown joint name or a non-finite target.
        """
        out = {}
        for name, value in targets.items():
            if name not in self._world.joint_limits:
                raise ValueError(f"unknown joint {name!r}; expected one of {JOINT_NAMES}")
            v = float(value)
            if not np.isfinite(v):
                raise ValueError(f"joint target for {name} must be finite, got {value!r}")
            lo, hi = self._world.joint_limits[name]
            out[name] = min(max(v, lo), hi)
            self.data.ctrl[self._world.actuator[name]] = out[name]
        return out

    def _snap_joints(self, pose: Mapping[str, float]) -> None:
        """Put the joints at ``pose`` immediately (scene start), targets included."""
        clamped = self.set_joint_targets({j: pose.get(j, 0.0) for j in JOINT_NAMES})
        for j, v in clamped.items():
            self.data.qpos[self._world.joint_qpos[j]] = v
            self.data.qvel[self._world.joint_dof[j]] = 0.0

    # ------------------------------------------------------------------ scenes
    def _show_only(self, names: Sequence[str]) -> None:
        m, w = self.model, self._world
        for name in self._shown:
            m.geom_group[w.object_geoms[name]] = HIDDEN_GROUP
            self.data.mocap_pos[w.object_body[name]] = _PARK
        for name in names:
            m.geom_group[w.object_geoms[name]] = SHOWN_GROUP
        self._shown = list(names)

    def _set_room(self, room: str) -> None:
        groups = self._option.geomgroup
        groups[:] = 0
        groups[0] = groups[SHOWN_GROUP] = 1
        groups[HANDHELD_GROUP if room == "handheld" else TABLE_GROUP] = 1
        self.model.light_active[:] = 0
        self.model.light_active[self._world.lights[room]] = 1
        # the headlight is dimmer in the table room: its lighting must differ from the hand-held room
        head = self.model.vis.headlight
        head.ambient[:] = (0.3, 0.3, 0.32) if room == "handheld" else (0.18, 0.16, 0.13)
        head.diffuse[:] = (0.3, 0.3, 0.32) if room == "handheld" else (0.2, 0.18, 0.15)

    def _rng(self, seed: int, *key: int) -> np.random.Generator:
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"scene seed must be a non-negative integer, got {seed!r}")
        return np.random.default_rng([self.config.seed, int(seed), *key])

    def scene_handheld(self, name: str, motion: str = "mixed", seed: int = 0) -> SceneInfo:
        """A person stands in front of the robot holding ``name`` and moves it by ``motion``.

        The person stands 0.85-1.0 m away; the object is held about 0.33 m in front of the person's
        chest (0.5-0.7 m from the robot, 0.4-0.8 m during ``scale``) near eye height, and is the closest
        thing to the head camera. The head starts looking at the object's nominal position.

        Raises:
            KeyError: unknown object; ValueError: unknown motion.
        """
        inst = self.catalog.get(name)
        if motion not in MOTIONS:
            raise ValueError(f"unknown motion {motion!r}; expected one of {MOTIONS}")
        rng = self._rng(seed, 1, inst.index, MOTIONS.index(motion))
        self._set_room("handheld")
        self._show_only([name])
        self._hide_boxes = frozenset()
        human_x = rng.uniform(0.85, 1.0)
        center = np.array([human_x - 0.33, rng.uniform(-0.05, 0.05), rng.uniform(1.0, 1.08)])
        base = _R_FLAT_SHOW if inst.category in FLAT_CATEGORIES else np.eye(3)
        yaw = rng.uniform(-0.35, 0.35)
        rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        self._motion = HandheldMotion(motion, center, mat2quat(rz @ base), rng)
        self._held = name
        self._human_base = np.array([human_x, center[1] - 0.12, 0.0])
        paint_human(self.model, self._world.human_geoms, rng)
        cam = np.array([0.0, 0.0, _NECK_PIVOT_Z]) + _HEAD_CAM_OFFSET
        d = center - cam
        home = {"neck_pitch": float(np.arctan2(-d[2], np.hypot(d[0], d[1]))),
                "neck_yaw": float(np.arctan2(d[1], d[0]))}
        self.scene = SceneInfo(kind="handheld", objects=[name], motion=motion, seed=seed, home=home)
        self._last_call = ("handheld", name, motion, seed)
        self._start(home)
        return self.scene

    def scene_table(self, group: int, arrangement: str = "A", objects: Sequence[str] | None = None,
                    seed: int = 0, shift: Sequence[str] | None = None) -> SceneInfo:
        """Objects of test group ``group`` (or the names in ``objects``) on the table, arranged ``arrangement``.

        Arrangements A and B differ in positions and headings; the head looks down at the table
        (neck pitch :data:`TABLE_NECK_PITCH`), the chest camera sees it too. ``shift`` names the factors of
        :mod:`r1det.sim.shift` that are on (default ``config.table_shift``); each draws from its own random
        stream of the scene, so turning one off leaves the others' draws as they were.

        Raises:
            ValueError: bad group, arrangement, shift factor or empty/duplicate object list; KeyError: unknown
            object.
        """
        if arrangement not in ("A", "B"):
            raise ValueError(f"arrangement must be 'A' or 'B', got {arrangement!r}")
        if objects is None:
            if not 0 <= int(group) < len(self.catalog.groups):
                raise ValueError(f"group must be 0..{len(self.catalog.groups) - 1}, got {group}")
            names = [inst.name for inst in self.catalog.groups[int(group)]]
        else:
            names = list(objects)
            if not names or len(set(names)) != len(names) or len(names) > 10:
                raise ValueError(f"objects must be 1..10 distinct catalog names, got {names}")
            for n in names:
                self.catalog.get(n)
        factors = check_factors(self.config.table_shift if shift is None else shift)
        key = (seed, 2, zlib.crc32(",".join(names).encode()), ord(arrangement))
        rng = self._rng(*key)
        distractors = pick_distractors(self.catalog, names, self._rng(*key, 3)) if "clutter" in factors else []
        on_table = names + distractors
        self._set_room("table")
        self._show_only(on_table)
        self._motion, self._held = None, None
        w = self._world
        for body in w.human_mocap.values():
            self.data.mocap_pos[body] = _PARK
        placed = place_on_table(w, self.catalog, on_table, factors, rng, self._rng(*key, 4))
        for n, p in placed.items():
            self.data.mocap_pos[w.object_body[n]] = p.position
            self.data.mocap_quat[w.object_body[n]] = p.quat
        poses = {n: p.pose for n, p in placed.items()}
        if "room" in factors:
            # one room per table: arrangements A and B of a group are on the same table in the same room (as
            # the paper's two sequences per group), so the room's stream leaves the arrangement out
            self._room.apply(draw_room_look(self._rng(*key[:3], 5)))
        else:
            self._room.restore()
        self._hide_boxes = frozenset(distractors)
        self._scene_key = key
        for fx in self._effects.values():
            fx.reset()
        pitch = neck_pitch_for(factors)
        home = {"neck_pitch": TABLE_NECK_PITCH if pitch is None else pitch}
        self.scene = SceneInfo(kind="table", objects=names, group=None if objects is not None else int(group),
                               arrangement=arrangement, seed=seed, home=home, shift=factors,
                               distractors=distractors, poses=poses)
        self._last_call = ("table", group, arrangement, None if objects is None else list(objects), seed, factors)
        self._start(home)
        return self.scene

    def _start(self, home: Mapping[str, float]) -> None:
        self._t_scene = 0.0
        self._snap_joints(home)
        self._apply_motion()
        mujoco.mj_forward(self.model, self.data)

    def _apply_motion(self) -> None:
        """Place the held object, the person's hand and arm at the current scene time."""
        if self._motion is None or self._held is None:
            return
        w, d = self._world, self.data
        pos, quat = self._motion.pose(self._t_scene)
        mid = w.object_body[self._held]
        d.mocap_pos[mid], d.mocap_quat[mid] = pos, quat
        dx = pos[0] - self._motion.center[0]
        base = self._human_base + np.array([0.6 * dx, 0.0, 0.0])  # the person leans with the object
        pose_person(d, w.human_mocap, base, pos, quat, w.geometry[self._held].half_extents)

    # ------------------------------------------------------------------ time
    def step(self) -> None:
        """Advance physics and the scripted person by one frame period (1 / rate_hz seconds)."""
        self._t_scene += 1.0 / self.config.rate_hz
        self._apply_motion()
        mujoco.mj_step(self.model, self.data, nstep=self._n_sub)
        mujoco.mj_forward(self.model, self.data)

    def reset(self) -> None:
        """Restart the current scene from its beginning (time 0, robot at the scene's home pose)."""
        mujoco.mj_resetData(self.model, self.data)
        self._seq = 0
        call = self._last_call
        if call[0] == "handheld":
            self.scene_handheld(call[1], call[2], call[3])
        else:
            self.scene_table(call[1], call[2], call[3], call[4], call[5])

    # ------------------------------------------------------------------ cameras
    def render(self, cameras: Sequence[str] = ("head",)) -> SimFrame:
        """Render the cameras named in ``cameras`` ("head", "torso") with ground truth.

        Raises:
            ValueError: for an unknown camera name.
        """
        cams = {}
        for name in cameras:
            if name not in self._world.camera_id:
                raise ValueError(f"unknown camera {name!r}; expected one of {CAMERAS}")
            rgb, depth, label = self._renderer.render(self.data, self._world.camera_id[name], self._option,
                                                      self._world.geom_instance)
            gt = boxes_from_labels(label, self._world.instance_names, self.config.min_visible_px)
            if self._hide_boxes:
                gt = [g for g in gt if g.label not in self._hide_boxes]
            if self.scene.kind == "table" and "camera" in self.scene.shift:
                rgb = self._camera_effects(name, rgb)
            cams[name] = CameraFrame(rgb=rgb, depth=depth, gt=gt)
        frame = SimFrame(seq=self._seq, stamp=float(self.data.time), cameras=cams, joints=self.joints())
        self._seq += 1
        return frame

    def image_sweep(self, camera: str, exposure_s: float) -> tuple[float, float]:
        """How far (pixels, image u right and v down) the image centre moves during ``exposure_s`` seconds at
        the camera's present angular velocity: the motion blur of a render now.

        Raises:
            ValueError: for an unknown camera name.
        """
        fx, fy, _, _ = self.intrinsics(camera)
        vel = np.zeros(6)  # [angular, linear] in the camera's frame (x right, y up, looking along -z)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_CAMERA, self._world.camera_id[camera],
                                 vel, 1)
        return float(fx * vel[1] * exposure_s), float(fy * vel[0] * exposure_s)

    def _camera_effects(self, camera: str, rgb: np.ndarray) -> np.ndarray:
        """``rgb`` as the camera factor's real camera would give it (blur of the camera's turn during the
        exposure, auto-exposure, noise; :mod:`r1det.sim.camera_effects`), reproducible per scene and seq."""
        fxs = self._effects[camera]
        rng = self._rng(*self._scene_key, 6, self._seq, CAMERAS.index(camera))
        return fxs.apply(rgb, self.image_sweep(camera, fxs.config.exposure_s), float(self.data.time), rng)

    def render_labels(self, camera: str = "head") -> np.ndarray:
        """Instance label image int32 [H, W] of ``camera``: index into ``catalog.instances`` or -1."""
        _, _, label = self._renderer.render(self.data, self._world.camera_id[camera], self._option,
                                            self._world.geom_instance)
        return label

    def intrinsics(self, camera: str) -> tuple[float, float, float, float]:
        """Pinhole intrinsics (fx, fy, cx, cy) in pixels, OpenCV convention (pixel centres at integers).

        Raises:
            ValueError: for an unknown camera name.
        """
        if camera not in self._world.camera_id:
            raise ValueError(f"unknown camera {camera!r}; expected one of {CAMERAS}")
        fovy = np.radians(self.model.cam_fovy[self._world.camera_id[camera]])
        f = (self.config.height / 2) / np.tan(fovy / 2)
        return float(f), float(f), (self.config.width - 1) / 2, (self.config.height - 1) / 2

    def camera_pose(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of ``camera``: position [3] (metres) and rotation [3, 3] whose columns are the
        OpenCV camera axes (x right, y down, z forward) in world coordinates."""
        cid = self._world.camera_id[camera]
        r_mj = self.data.cam_xmat[cid].reshape(3, 3)  # MuJoCo: x right, y up, looks along -z
        return self.data.cam_xpos[cid].copy(), r_mj @ np.diag([1.0, -1.0, -1.0])

    def project(self, camera: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points into ``camera``.

        Args:
            points: float [N, 3] world points (metres).

        Returns:
            pixels float [N, 2] (u, v) (OpenCV convention: round to get the pixel index) and depth float [N]
            along the optical axis in metres (<= 0: behind the camera). Empty [0, 2] / [0] for no points.
        """
        pts = np.asarray(points, float).reshape(-1, 3)
        pos, r = self.camera_pose(camera)
        pc = (pts - pos) @ r  # [N, 3] camera coordinates
        fx, fy, cx, cy = self.intrinsics(camera)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([fx * pc[:, 0] / z + cx, fy * pc[:, 1] / z + cy], 1)
        return uv, z

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position [3] and quaternion [4] of a shown catalog object."""
        mid = self._world.object_body[self.catalog.get(name).name]
        return self.data.mocap_pos[mid].copy(), self.data.mocap_quat[mid].copy()

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        self._renderer.close()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
