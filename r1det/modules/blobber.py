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

from r1det.bus import Detections, Image
from r1det.config import build_config, config_to_dict, library_config
from r1det.module import Module, ModuleConfig
from r1det.perception.blob import BlobConfig, closest_blob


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
    COMMANDS = {"set <param> <value>": "change a blob parameter ("
                                       + " ".join(f.name for f in dataclasses.fields(BlobConfig)) + ")"}

    def configure(self) -> None:
        cfg = self.config
        self.blob_cfg = library_config(BlobConfig, cfg)
        self.frames = 0
        self.blobs = 0
        self.wrong_encoding = 0
        self.roi_out = self.node.out_port(cfg.output, Detections)
        # Event-driven: each depth frame is processed as it arrives, on the port's callback thread.
        self.depth_in = self.node.in_port(cfg.input, Image, callback=self.on_depth)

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
                                      boxes=np.asarray([blob.box], np.float32), scores=[1.0],
                                      labels=["blob"], classes=["blob"], width=msg.width, height=msg.height))

    def respond(self, words: list[Any]) -> str | None:
        if words[0] != "set":
            return None
        if len(words) != 3:
            return "fail usage: set <param> <value>"
        key, value = str(words[1]), words[2]
        params = config_to_dict(self.blob_cfg)
        if key not in params:
            return f"fail unknown parameter {key!r}; known: {', '.join(params)}"
        try:
            self.blob_cfg = build_config(BlobConfig, {**params, key: value})
        except (ValueError, TypeError) as e:
            return f"fail {e}"
        return f"ok {key} = {getattr(self.blob_cfg, key)}"

    def status(self) -> dict[str, Any]:
        return {"frames": self.frames, "blobs": self.blobs, "wrong_encoding": self.wrong_encoding,
                "blob": config_to_dict(self.blob_cfg)}
