"""``r1det module detector``: the on-line detector (``OnlineDetector``) on the bus.

In: ``/detection/img:i`` (Image rgb8, e.g. from ``/r1sim/head/rgbImage:o``), ``/detection/annotations:i``
(Detections: the blobber's box, tagged with the ``seq`` of its frame, from ``/blobExtractor/roi:o``),
``/detection/refine/annotations:i`` (Annotation: boxes and labels for a frame offered in refinement).
Out: ``/detection/dets:o`` (Detections with ``image_seq``, and the full class list in ``classes``; also
one message without boxes, ``image_seq`` -1, whenever the classes change), ``/detection/img:o`` (the
frame with its detections drawn), ``/detection/refine/image:o`` and ``/detection/refine/predictions:o``
(frames offered for annotation and the detector's guesses on them, in the refine state).

Behaviour, states and commands: :mod:`r1det.detection.service.service` (the states: ``fsm/detector.toml``);
the module draws the detections on ``/detection/img:o``. Models live in ``data_dir`` (default
``$R1DET_DATA`` or ``$XDG_DATA_HOME/r1det``, under ``detector/``); the last model is reloaded at start.
"""
from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus import Annotation, Detections, Image, InPort, OutPort
from r1det.bus.config import data_home
from r1det.config import library_config
from r1det.detection.online.config import OnlineDetectorConfig
from r1det.detection.service.commands import HELP
from r1det.detection.service.config import DetectorServiceConfig
from r1det.drawing import draw_scored_boxes
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec

_DEFAULTS = OnlineDetectorConfig()


@dataclass(frozen=True)
class DetectorModuleConfig(ModuleConfig, DetectorServiceConfig):
    """The module's ports and compute settings, and every :class:`DetectorServiceConfig` setting
    (train_frames, train_timeout, autoload, ...)."""

    name: str = "detection"
    period: float = 0.1
    img: str = "/detection/img:i"
    annotations: str = "/detection/annotations:i"
    refine_annotations: str = "/detection/refine/annotations:i"
    dets: str = "/detection/dets:o"
    drawn: str = "/detection/img:o"
    refine_image: str = "/detection/refine/image:o"
    refine_predictions: str = "/detection/refine/predictions:o"
    data_dir: str = ""            # "" = <$R1DET_DATA or XDG data dir>/detector
    weights: str = ""             # off-line stage weights; "" = the shipped ones
    threads: int = 2              # torch CPU threads
    max_rate: float = 15.0        # frames scored per second at most (0: every frame it can)
    test_proposals: int = 100     # RoIs scored per frame (ExtractorConfig.test_proposals)
    # test-time post-processing (OnlineDetectorConfig)
    score_threshold: float = _DEFAULTS.score_threshold
    nms_iou: float = _DEFAULTS.nms_iou
    max_detections: int = _DEFAULTS.max_detections

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.threads <= 0 or self.max_rate < 0 or self.test_proposals <= 0:
            raise ValueError("threads and test_proposals must be positive, max_rate >= 0")
        if not 0 < self.nms_iou <= 1 or self.max_detections <= 0:
            raise ValueError(f"nms_iou must be in (0, 1] and max_detections positive, got {self.nms_iou}, "
                             f"{self.max_detections}")

    def post_processing(self, base: OnlineDetectorConfig) -> OnlineDetectorConfig:
        """``base`` with this config's test-time settings."""
        return dataclasses.replace(base, score_threshold=self.score_threshold, nms_iou=self.nms_iou,
                                   max_detections=self.max_detections)


def draw_detections(rgb: np.ndarray, dets) -> np.ndarray:
    """A copy of ``rgb`` (uint8 [H, W, 3]) with each detection's box, label and score drawn in its class colour."""
    return draw_scored_boxes(rgb, dets.boxes.numpy(), dets.scores.tolist(), dets.labels)


class DetectorModule(Module):
    kind = "detector"
    Config = DetectorModuleConfig
    config: DetectorModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    img_in: InPort[Image]
    ann_in: InPort[Detections]
    refine_in: InPort[Annotation]
    dets_out: OutPort
    drawn_out: OutPort
    refine_img_out: OutPort
    refine_pred_out: OutPort
    COMMANDS = HELP
    SETTINGS = ("train_frames", "train_timeout", "score_threshold", "nms_iou", "max_detections", "autosave_dataset")

    @classmethod
    def ports(cls, cfg: DetectorModuleConfig) -> tuple[PortSpec, ...]:
        return (
            # every frame is kept (to pair with its blob box); scoring takes the newest
            PortSpec("img_in", cfg.img, "in", Image, strict=True, queue_size=8, handler=cls._on_image,
                     doc="rgb8 frames to detect on and to learn from (connect `/r1sim/head/rgbImage:o`)"),
            PortSpec("ann_in", cfg.annotations, "in", Detections, strict=True, handler=cls._on_box,
                     doc="the automatic box of each frame (connect `/blobExtractor/roi:o`); used while teaching"),
            PortSpec("refine_in", cfg.refine_annotations, "in", Annotation, strict=True, handler=cls._on_annotation,
                     doc="boxes and labels for a frame offered during refinement "
                         "(by `image_seq`, or carrying the image)"),
            PortSpec("dets_out", cfg.dets, "out", Detections,
                     doc="per scored frame: boxes, scores, labels, `image_seq` and the class list in `classes`; "
                         "one message without boxes (`image_seq` −1) whenever the classes change"),
            PortSpec("drawn_out", cfg.drawn, "out", Image,
                     doc="the frame with its detections drawn (only computed while someone reads it)"),
            PortSpec("refine_img_out", cfg.refine_image, "out", Image, strict=True,
                     doc="in the refine state, each scored frame, for the selector / annotators"),
            PortSpec("refine_pred_out", cfg.refine_predictions, "out", Detections, strict=True,
                     doc="in the refine state, the detector's guesses on that frame"),
        )

    def configure(self) -> None:
        from pathlib import Path

        import torch

        from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
        from r1det.detection.online.detector import OnlineDetector
        from r1det.detection.service.service import DetectorService, Outputs
        from r1det.detection.service.store import ModelStore

        cfg = self.config
        torch.set_num_threads(cfg.threads)
        extractor = FeatureExtractor.from_weights(Path(cfg.weights) if cfg.weights else None,
                                                  ExtractorConfig(test_proposals=cfg.test_proposals))
        root = Path(cfg.data_dir) if cfg.data_dir else data_home() / "detector"
        scfg = library_config(DetectorServiceConfig, cfg)
        outputs = Outputs(detections=self._publish_dets, drawn=self._publish_drawn, refine=self._publish_refine,
                          wants_drawn=self.drawn_out.has_readers)
        detector = OnlineDetector(extractor, cfg.post_processing(OnlineDetectorConfig()))
        self.service = DetectorService(detector, ModelStore(root), scfg, outputs)
        self.wrong_encoding = 0
        self._seq = itertools.count(1)  # dets are published by the worker and by commands: an atomic counter
        self._size = (0, 0)  # width, height of the frames received: the size Detections carry
        # scoring, teaching and training run off the module lock; service.work waits up to 0.2 s for work
        self.work = self.worker(lambda: self.service.work(timeout=0.2), name="detector",
                                min_interval=1.0 / cfg.max_rate if cfg.max_rate > 0 else 0.0, idle_wait=0.0,
                                stop_timeout=30.0)

    def reconfigure(self, old: DetectorModuleConfig, new: DetectorModuleConfig) -> None:
        self.service.config = library_config(DetectorServiceConfig, new)
        self.service.detector.config = new.post_processing(self.service.detector.config)

    # ------------------------------------------------------------ ports -> service
    def _on_image(self, msg: Image) -> None:
        if msg.encoding != "rgb8":
            self.wrong_encoding += 1
            return
        self._size = (msg.width, msg.height)
        self.service.on_image(msg.seq, msg.stamp, msg.data)

    def _on_box(self, msg: Detections) -> None:
        if len(msg.boxes):
            self.service.on_box(msg.image_seq, msg.boxes[int(np.argmax(msg.scores))])

    def _on_annotation(self, msg: Annotation) -> None:
        image = msg.image.data if msg.image is not None and msg.image.encoding == "rgb8" else None
        self.service.on_annotation(msg.image_seq, msg.boxes, msg.labels, image, msg.annotator)

    # ------------------------------------------------------------ service -> ports (worker and RPC threads)
    def _publish_dets(self, image_seq: int, stamp: float, dets, classes: list[str]) -> None:
        self.dets_out.write(Detections(seq=next(self._seq), stamp=stamp, image_seq=image_seq,
                                       boxes=dets.boxes.numpy().astype(np.float32),
                                       scores=dets.scores.numpy().astype(np.float32),
                                       labels=list(dets.labels), classes=list(classes),
                                       width=self._size[0], height=self._size[1]))

    def _publish_drawn(self, image_seq: int, stamp: float, rgb: np.ndarray, dets) -> None:
        drawn = draw_detections(rgb, dets)
        h, w = drawn.shape[:2]
        self.drawn_out.write(Image(seq=image_seq, stamp=stamp, width=w, height=h, encoding="rgb8", data=drawn))

    def _publish_refine(self, image_seq: int, stamp: float, rgb: np.ndarray, dets) -> None:
        h, w = rgb.shape[:2]
        self.refine_img_out.write(Image(seq=image_seq, stamp=stamp, width=w, height=h, encoding="rgb8", data=rgb))
        self.refine_pred_out.write(Detections(seq=image_seq, stamp=stamp, image_seq=image_seq,
                                              boxes=dets.boxes.numpy().astype(np.float32),
                                              scores=dets.scores.numpy().astype(np.float32),
                                              labels=list(dets.labels), classes=self.service.detector.classes,
                                              width=w, height=h))

    # ------------------------------------------------------------ module
    def respond(self, words: list[Any]) -> str | None:
        return self.service.command(words)

    def status(self) -> dict[str, Any]:
        return {**self.service.status(), "wrong_encoding": self.wrong_encoding}
