"""MuJoCo simulation of R1, a human teacher, two rooms and a procedural object catalog.

``MUJOCO_GL`` must be chosen before mujoco is imported; headless machines need EGL (or OSMesa), so this
is the one place that reads/sets it: it defaults to ``egl`` unless the user set something else.
"""
import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")

from .catalog import Catalog, ObjectInstance  # noqa: E402
from .config import CAMERAS, JOINT_NAMES, SimConfig  # noqa: E402
from .frame import CameraFrame, Frame, GtBox  # noqa: E402
from .motion import MOTIONS  # noqa: E402
from .simulator import SceneInfo, Simulator  # noqa: E402

__all__ = [
    "CAMERAS", "JOINT_NAMES", "MOTIONS", "CameraFrame", "Catalog", "Frame", "GtBox", "ObjectInstance",
    "SceneInfo", "SimConfig", "Simulator",
]
