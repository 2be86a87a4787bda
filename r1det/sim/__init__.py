"""MuJoCo simulation of R1, a human teacher, two rooms and a procedural object catalog.

This is the one place that reads the environment for the simulator: ``MUJOCO_GL`` picks MuJoCo's
OpenGL backend. Headless machines need EGL (or OSMesa), so it defaults to ``egl`` when unset. MuJoCo
reads the variable when it is first imported; :data:`GL_BACKEND` keeps the choice so that the
renderer uses it even when ``mujoco`` was imported before ``r1det.sim`` (with the variable unset
MuJoCo would otherwise pick GLFW, which needs a display).
"""
import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
#: OpenGL backend of the simulator's renderers ("egl", "osmesa", "glfw", ...).
GL_BACKEND: str = _os.environ["MUJOCO_GL"].strip().lower()

from .catalog import Catalog, ObjectInstance  # noqa: E402
from .config import CAMERAS, JOINT_NAMES, SimConfig  # noqa: E402
from .frame import CameraFrame, Frame, GtBox  # noqa: E402
from .motion import MOTIONS  # noqa: E402
from .simulator import SceneInfo, Simulator  # noqa: E402

__all__ = [
    "CAMERAS", "GL_BACKEND", "JOINT_NAMES", "MOTIONS", "CameraFrame", "Catalog", "Frame", "GtBox",
    "ObjectInstance", "SceneInfo", "SimConfig", "Simulator",
]
