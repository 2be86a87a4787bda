"""One file per process. ``MODULES`` maps a module kind to ``module:Class`` (imported lazily, so
``r1det module camera`` does not import torch or MuJoCo)."""
from __future__ import annotations

import importlib

MODULES: dict[str, str] = {
    "camera": "r1det.modules.camera:CameraModule",
    "blobber": "r1det.modules.blobber:BlobberModule",
    "sim": "r1det.modules.sim:SimModule",
    "gaze": "r1det.modules.gaze:GazeModule",
    "manager": "r1det.modules.manager:ManagerModule",
    "detector": "r1det.modules.detector:DetectorModule",
    "explorer": "r1det.modules.explorer:ExplorerModule",
    "tracker": "r1det.modules.tracker:TrackerModule",
    "selector": "r1det.modules.selector:SelectorModule",
    "teacher": "r1det.modules.teacher:TeacherModule",
    "annotator": "r1det.modules.annotator:AnnotatorModule",
}


def load_module_class(kind: str):
    try:
        target = MODULES[kind]
    except KeyError:
        raise ValueError(f"unknown module {kind!r}; known: {', '.join(sorted(MODULES))}") from None
    mod, _, cls = target.partition(":")
    return getattr(importlib.import_module(mod), cls)
