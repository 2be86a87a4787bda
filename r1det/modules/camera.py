"""``r1det module camera``: real images into the pipeline, from a webcam, a video file or a folder.

``--set source=0`` (webcam index), ``source=clip.mp4`` or ``source=frames/`` (``*.png``/``*.jpg`` in
name order; a ``<stem>.depth.npy`` float32 [H, W] metres beside an image is published as its depth
frame, so a folder written by ``r1det record`` plays back as a camera). Publishes
``<prefix>/rgbImage:o`` and, when there is depth, ``<prefix>/depthImage:o`` with matching ``seq`` and
``stamp``. ``--set prefix=/r1sim/head`` makes it stand in for the simulator's head camera.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from r1det.bus import Image, OutPort
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


@dataclass(frozen=True)
class CameraConfig(ModuleConfig):
    name: str = "camera"
    source: str = "0"
    prefix: str = "/camera"
    rate: float = 30.0
    loop: bool = True
    paused: bool = False  # start paused (``resume`` on the RPC port starts the stream)
    width: int = 0   # 0: keep the source size
    height: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rate <= 0:
            raise ValueError("rate must be positive (frames per second)")
        if (self.width == 0) != (self.height == 0):
            raise ValueError("give both width and height, or neither")


class FolderSource:
    """Images of a folder in name order; depth from ``<stem>.depth.npy`` when present."""

    def __init__(self, folder: Path, loop: bool) -> None:
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise ValueError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
        self.loop = loop
        self.i = 0

    def read(self) -> tuple[np.ndarray, np.ndarray | None] | None:
        if self.i >= len(self.files):
            if not self.loop:
                return None
            self.i = 0
        path = self.files[self.i]
        self.i += 1
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read image {path}")
        depth_file = path.with_name(path.stem + ".depth.npy")
        depth = np.load(depth_file).astype(np.float32) if depth_file.exists() else None
        return bgr[:, :, ::-1].copy(), depth

    def close(self) -> None:
        pass


class CaptureSource:
    """A webcam (integer index) or a video file through OpenCV."""

    def __init__(self, source: str, loop: bool) -> None:
        self.cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
        if not self.cap.isOpened():
            raise ValueError(f"cannot open camera or video {source!r}")
        self.loop = loop and not source.isdigit()

    def read(self) -> tuple[np.ndarray, None] | None:
        ok, bgr = self.cap.read()
        if not ok and self.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, bgr = self.cap.read()
        if not ok:
            return None
        return bgr[:, :, ::-1].copy(), None

    def close(self) -> None:
        self.cap.release()


def open_source(source: str, loop: bool):
    p = Path(source)
    if p.is_dir():
        return FolderSource(p, loop)
    if not source.isdigit() and not p.exists():
        raise ValueError(f"camera source {source!r} is neither a webcam index, a video file nor a folder")
    return CaptureSource(source, loop)


class CameraModule(Module):
    kind = "camera"
    Config = CameraConfig
    config: CameraConfig
    # the ports of ports(), opened as attributes by the runtime
    rgb_out: OutPort
    depth_out: OutPort
    COMMANDS = {"pause": "stop publishing", "resume": "publish again"}
    SETTINGS = ("rate",)

    @classmethod
    def ports(cls, cfg: CameraConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("rgb_out", f"{cfg.prefix}/rgbImage:o", "out", Image, doc="rgb8 frames"),
                PortSpec("depth_out", f"{cfg.prefix}/depthImage:o", "out", Image,
                         doc="depth32f (m), same `seq` and `stamp` as the RGB frame; only when the source has depth"))

    def configure(self) -> None:
        cfg = self.config
        self.source = open_source(cfg.source, cfg.loop)
        self.paused = cfg.paused
        self.finished = False
        self.published = 0
        self.next_t = time.monotonic()

    def update(self) -> None:
        if self.paused or self.finished or time.monotonic() < self.next_t:
            return
        self.next_t += 1.0 / self.config.rate
        if self.next_t < time.monotonic():
            self.next_t = time.monotonic()
        frame = self.source.read()
        if frame is None:
            self.finished = True
            return
        rgb, depth = frame
        cfg = self.config
        if cfg.width:
            rgb = cv2.resize(rgb, (cfg.width, cfg.height), interpolation=cv2.INTER_AREA)
            if depth is not None:
                depth = cv2.resize(depth, (cfg.width, cfg.height), interpolation=cv2.INTER_NEAREST)
        seq, stamp = self.published, time.time()
        self.rgb_out.write(Image.rgb(rgb, seq=seq, stamp=stamp))
        if depth is not None:
            self.depth_out.write(Image.depth(depth, seq=seq, stamp=stamp))
        self.published += 1

    def respond(self, words: list[Any]) -> str | None:
        if words == ["pause"]:
            self.paused = True
            return "ok paused"
        if words == ["resume"]:
            self.paused = False
            self.next_t = time.monotonic()
            return "ok resumed"
        return None

    def status(self) -> dict[str, Any]:
        return {"published": self.published, "paused": self.paused, "finished": self.finished}

    def close(self) -> None:
        self.source.close()
