"""MuJoCo simulation of R1, a person showing objects, two rooms and a procedural object catalog.

Importing the package prepares the process (:func:`r1det.process.prepare_process`: ``MUJOCO_GL``
defaults to ``egl``, and triton's library is loaded before any OpenGL context, so torch may be imported
after the simulator has rendered). :data:`GL_BACKEND` is the OpenGL backend the renderers use.
"""
from r1det.process import prepare_process as _prepare_process

#: OpenGL backend of the simulator's renderers ("egl", "osmesa", "glfw", ...).
GL_BACKEND: str = _prepare_process()

from .catalog import Catalog, ObjectInstance  # noqa: E402
from .config import SimConfig  # noqa: E402
from .frame import CameraFrame, GtBox, SimFrame  # noqa: E402
from .motion import MOTIONS  # noqa: E402
from .simulator import SceneInfo, Simulator  # noqa: E402

__all__ = [
    "GL_BACKEND", "MOTIONS", "CameraFrame", "Catalog", "GtBox", "ObjectInstance", "SceneInfo", "SimConfig",
    "SimFrame", "Simulator",
]
