"""``r1det module blobber``: closest depth blob → ``/blobExtractor/roi:o``.

In: ``/blobExtractor/depth:i`` (Image depth32f). Out: ``/blobExtractor/roi:o`` (Detections with one box
labelled ``blob``, score 1, ``image_seq`` = the ``seq`` of the depth frame it came from, so the detector
pairs each box with the RGB frame of the same ``seq``; no message when there is no blob).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus import Detections, Image, InPort, OutPort
from r1det.config import config_to_dict, library_config
from r1det.module import Module, ModuleConfig
from r1det.perception.blob import BlobConfig, closest_blob
from r1det.portspec import PortSpec


@dataclass(frozen=True)
class BlobberConfig(ModuleConfig, BlobConfig):
    """The module's ports, and every :class:`BlobConfig` setting (near, far, ...)."""

    name: str = "blobber"
    period: float = 0.1
    input: str = "/blobExtractor/depth:i"
    output: str = "/blobExtractor/roi:o"


class BlobberModule(Module):
    kind = "blobber"
    Config = BlobberConfig
    config: BlobberConfig
    # the ports of ports(), opened as attributes by the runtime
    depth_in: InPort[Image]
    roi_out: OutPort
    SETTINGS = tuple(f.name for f in dataclasses.fields(BlobConfig))  # every blob parameter, live

    @classmethod
    def ports(cls, cfg: BlobberConfig) -> tuple[PortSpec, ...]:
        # event-driven: each depth frame is processed as it arrives (the newest, when it falls behind)
        return (PortSpec("depth_in", cfg.input, "in", Image, handler=cls.on_depth, doc="depth32f frames (m)"),
                PortSpec("roi_out", cfg.output, "out", Detections,
                         doc="the closest blob: one box labelled `blob`, `image_seq` = the depth frame's `seq`"))

    def configure(self) -> None:
        self.blob_cfg = library_config(BlobConfig, self.config)
        self.frames = 0
        self.blobs = 0
        self.wrong_encoding = 0

    def on_depth(self, msg: Image) -> None:
        if msg.encoding != "depth32f":
            self.wrong_encoding += 1
            return
        self.frames += 1
        blob = closest_blob(msg.data, self.blob_cfg)
        if blob is None:
            return
        self.blobs += 1
        self.roi_out.write(Detections(seq=msg.seq, stamp=msg.stamp, image_seq=msg.seq,
                                      boxes=np.asarray([blob.box], np.float32), scores=np.ones(1, np.float32),
                                      labels=["blob"], classes=["blob"], width=msg.width, height=msg.height))

    def reconfigure(self, old: BlobberConfig, new: BlobberConfig) -> None:
        self.blob_cfg = library_config(BlobConfig, new)

    def status(self) -> dict[str, Any]:
        return {"frames": self.frames, "blobs": self.blobs, "wrong_encoding": self.wrong_encoding,
                "blob": config_to_dict(self.blob_cfg)}
