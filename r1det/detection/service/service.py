"""The detector's behaviour behind ``r1det module detector``, without Zenoh: states, commands, teaching,
refinement, and the files of the data directory. The module only connects ports to these methods.

States (``status()["state"]``), as the manager expects (``r1det/manager/dialogue.py``):

- ``inference`` (default): each new RGB frame is scored; the result goes to ``outputs.detections``.
- ``train``: after ``train <label>``, blob boxes (``on_box``) are paired with the RGB frames of the same
  ``seq`` (``on_image``) until ``train_frames`` samples; the worker extracts their features in batches
  while collection goes on, then trains the class (replacing it if it existed), the model is saved as ``last`` and the state returns to ``inference``
  with ``last_trained = label``. ``train_timeout`` seconds without enough frames aborts the teaching.
- ``refine``: after ``start refinement``, every scored frame is also offered for annotation
  (``outputs.refine``) and kept; annotations (``on_annotation``, by ``image_seq``) are stored; after
  ``stop refinement`` the worker appends them to the dataset and retrains the touched classes, then
  returns to ``inference``.

Threads: ``on_*`` are called by the ports' threads, ``command`` by the RPC thread and ``work`` by one
worker thread; the detector itself is used only under ``self._det_lock``.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from r1det.detection.online.detector import DetectionResult, OnlineDetector
from r1det.detection.service.store import ModelStore
from r1det.detection.service.teaching import Collector, FrameBuffer
from r1det.drawing import class_color, draw_labelled_boxes

log = logging.getLogger(__name__)

STATES = ("inference", "train", "refine")
_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
LAST = "last"


@dataclass(frozen=True)
class DetectorServiceConfig:
    """Settings of the detector's behaviour.

    train_frames: frames collected per ``train`` (150 in the paper). train_timeout: seconds to collect them.
    min_box_px: blob boxes with a side below this (pixels) are not used for training.
    frame_buffer: RGB frames kept to pair with late boxes. refine_buffer: frames offered for annotation kept.
    autoload: reload the ``last`` model (and dataset, if one was saved) at start.
    autosave_dataset: also save the dataset as ``last`` after each change (150 MB per class in float16:
        off by default; ``save dataset <name>`` saves it on demand).
    """

    train_frames: int = 150
    train_timeout: float = 60.0
    min_box_px: float = 8.0
    frame_buffer: int = 90
    refine_buffer: int = 600
    autoload: bool = True
    autosave_dataset: bool = False

    def __post_init__(self) -> None:
        if self.train_frames <= 0 or self.train_timeout <= 0 or self.frame_buffer <= 0 or self.refine_buffer <= 0:
            raise ValueError("train_frames, train_timeout, frame_buffer and refine_buffer must be positive")


@dataclass
class Outputs:
    """Where results go (the module binds these to ports).

    detections(image_seq, stamp, dets, classes): every scored frame, and once after each change of classes
        (image_seq -1, no boxes). drawn(image_seq, stamp, rgb): the frame with boxes drawn.
    refine(image_seq, stamp, rgb, dets): a frame offered for annotation in the refine state.
    """

    detections: Callable[[int, float, DetectionResult, list[str]], None] = lambda *a: None
    drawn: Callable[[int, float, np.ndarray], None] = lambda *a: None
    refine: Callable[[int, float, np.ndarray, DetectionResult], None] = lambda *a: None
    wants_drawn: Callable[[], bool] = lambda: True


@dataclass
class TrainRecord:
    """One class taught: frames used, seconds collecting them (features are extracted meanwhile) and
    seconds from the last frame to the trained class."""

    label: str
    frames: int
    collect_s: float
    train_s: float


@dataclass
class _Job:
    kind: str  # "train" | "refine" | "retrain"
    label: str = ""
    samples: list = field(default_factory=list)
    started: float = 0.0
    source: Collector | None = None  # the collector a train job comes from


class DetectorService:
    """Commands and states of the detector (see the module docstring).

    Args:
        detector: the on-line detector (its extractor included).
        store: where models and datasets are saved.
        config: behaviour settings.
        outputs: where results are published.
        clock: monotonic seconds.
    """

    COMMANDS = {
        "train <label>": "collect frames with the blob's box and learn <label> (replaces it if known)",
        "forget <label>": "forget one class",
        "forget all": "forget every class and the whole dataset",
        "start refinement": "offer each frame for annotation and keep the annotations",
        "stop refinement": "add the annotations to the dataset and retrain the classes they touch",
        "save model <name>": "save classifiers and refiners as <name>",
        "load model <name>": "load a saved model",
        "save dataset <name>": "save the stored training data as <name>",
        "load dataset <name>": "load saved training data and retrain every class from it",
        "list classes": "the known classes",
        "list models": "saved models and datasets",
        "set <param> <value>": "change a setting (train_frames train_timeout score_threshold nms_iou max_detections)",
    }

    def __init__(self, detector: OnlineDetector, store: ModelStore, config: DetectorServiceConfig = DetectorServiceConfig(),
                 outputs: Outputs | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.detector = detector
        self.store = store
        self.config = config
        self.outputs = outputs or Outputs()
        self.clock = clock
        self.state = "inference"
        self.last_trained = ""
        self.last_error = ""
        self.history: list[TrainRecord] = []
        self.frames_in = 0
        self.frames_scored = 0
        self.predict_ms = 0.0
        self.annotations = 0
        self._buffer = FrameBuffer(config.frame_buffer)
        self._collector: Collector | None = None
        self._collect_started = 0.0
        self._collect_s = 0.0
        self._prepared: list = []  # extracted training frames of the class being collected
        self._n_prepared = 0       # samples of the collector already extracted
        self._job: _Job | None = None
        self._latest: tuple[int, float, np.ndarray] | None = None
        self._refine_frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self._refine_samples: OrderedDict[int, tuple[np.ndarray, list[tuple[str, np.ndarray]]]] = OrderedDict()
        self._lock = threading.Lock()        # state, latest frame, collector, job
        self._det_lock = threading.Lock()    # the detector
        self._wake = threading.Condition(self._lock)
        if config.autoload:
            self._autoload()

    # ------------------------------------------------------------------ inputs (port threads)
    def on_image(self, seq: int, stamp: float, image: np.ndarray) -> None:
        """A new RGB frame uint8 [H, W, 3]."""
        self._buffer.put(seq, image)
        with self._lock:
            self.frames_in += 1
            self._latest = (seq, stamp, image)
            collector = self._collector
            self._wake.notify_all()
        if collector is not None:
            collector.add_image(seq, image)
            self._check_collected()

    def on_box(self, image_seq: int, box: np.ndarray) -> None:
        """An automatic box (the blob's) measured on frame ``image_seq``; used in the train state only."""
        with self._lock:
            collector = self._collector
        if collector is not None:
            collector.add_box(image_seq, box)
            self._check_collected()

    def on_annotation(self, image_seq: int, boxes: np.ndarray, labels: list[str], image: np.ndarray | None = None) -> bool:
        """Boxes and labels given for a frame offered in the refine state; False if it cannot be used."""
        with self._lock:
            if self.state != "refine" or self._job is not None:
                return False
            if image is None:
                image = self._refine_frames.get(image_seq)
            if image is None:
                return False
            pairs = [(str(label), np.asarray(b, np.float32)) for b, label in zip(boxes, labels)]
            self._refine_samples[image_seq] = (image, pairs)
            self.annotations += 1
            return True

    def _check_collected(self) -> None:
        with self._lock:
            c = self._collector
            if c is None or not c.done:
                return
            self._collector = None
            self._job = _Job("train", c.label, list(c.samples), self.clock(), source=c)
            self._collect_s = self.clock() - self._collect_started
            self._wake.notify_all()

    # ------------------------------------------------------------------ worker
    def work(self, timeout: float = 0.2) -> bool:
        """One step of the worker thread: run a pending job, or score the newest frame. False if idle."""
        with self._lock:
            if self._collector is not None and self.clock() - self._collect_started > self.config.train_timeout:
                c, self._collector = self._collector, None
                self._prepared, self._n_prepared = [], 0
                self.state = "inference"
                self.last_error = (f"teaching {c.label} timed out after {self.config.train_timeout:g} s "
                                   f"with {c.count}/{c.target} frames")
                log.warning("%s", self.last_error)
            if self._job is None and (self._latest is None or self.state == "train"):
                self._wake.wait(timeout)  # woken by a new frame, a finished collection or a command
            job, self._job = self._job, None
            latest = None
            if job is None and self.state != "train":
                latest, self._latest = self._latest, None
            if job is not None:
                self._job = job  # stays visible (busy) until done
            collector = self._collector
        if job is not None:
            self._run_job(job)
            return True
        if latest is not None:
            self._score(*latest)
            return True
        if collector is not None:
            return self._prepare_some(collector)
        return False

    def _prepare_some(self, collector: Collector) -> bool:
        """Extract the next batch of collected samples while collection goes on (the slow part of training)."""
        step = self.detector.config.extract_batch_size
        batch = collector.samples_from(self._n_prepared, step)
        if len(batch) < step:
            return False
        with self._det_lock:
            frames = self.detector.prepare(collector.label, batch)
        with self._lock:
            if self._collector is collector or (self._job is not None and self._job.source is collector):
                self._prepared += frames
                self._n_prepared += len(batch)
        return True

    def _score(self, seq: int, stamp: float, image: np.ndarray) -> None:
        t0 = time.perf_counter()
        with self._det_lock:
            dets = self.detector.predict(image)
            classes = self.detector.classes
        self.predict_ms = 1000 * (time.perf_counter() - t0)
        self.frames_scored += 1
        self.outputs.detections(seq, stamp, dets, classes)
        if self.outputs.wants_drawn():
            texts = [f"{lab} {s:.2f}" for lab, s in zip(dets.labels, dets.scores.tolist())]
            self.outputs.drawn(seq, stamp, draw_labelled_boxes(image, dets.boxes.numpy(), texts,
                                                               [class_color(lab) for lab in dets.labels]))
        with self._lock:
            refining = self.state == "refine" and self._job is None
            if refining:
                self._refine_frames[seq] = image
                while len(self._refine_frames) > self.config.refine_buffer:
                    self._refine_frames.popitem(last=False)
        if refining:
            self.outputs.refine(seq, stamp, image, dets)

    def _run_job(self, job: _Job) -> None:
        t0 = time.perf_counter()
        try:
            with self._det_lock:
                if job.kind == "train":
                    rest = self.detector.prepare(job.label, job.samples[self._n_prepared:]) \
                        if len(job.samples) > self._n_prepared else []
                    self.detector.train_prepared(job.label, self._prepared + rest)
                elif job.kind == "refine":
                    if job.samples:
                        self.detector.refine(job.samples)
                else:
                    self.detector.retrain()
                classes = self.detector.classes
                self._autosave()
            error = ""
        except (ValueError, RuntimeError, OSError) as e:
            error = f"{job.kind} {job.label} failed: {e}".replace("  ", " ")
            log.error("%s", error)
            with self._det_lock:
                classes = self.detector.classes
        train_s = time.perf_counter() - t0
        with self._lock:
            self._prepared, self._n_prepared = [], 0
            self._job = None
            self.state = "inference"
            self.last_error = error
            if job.kind == "train" and not error:
                self.last_trained = job.label
                self.history.append(TrainRecord(job.label, len(job.samples), round(self._collect_s, 2), round(train_s, 2)))
            elif job.kind == "refine" and not error:
                self.last_trained = ""
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)  # the new class list

    def _autosave(self) -> None:
        """Called under the detector lock after each change."""
        self.detector.save_model(self.store.path("model", LAST))
        self.store.set_last("model", LAST)
        if self.config.autosave_dataset:
            self.detector.save_dataset(self.store.path("dataset", LAST))
            self.store.set_last("dataset", LAST)

    def _autoload(self) -> None:
        last = self.store.last()
        try:
            if "dataset" in last:
                self.detector.load_dataset(self.store.path("dataset", last["dataset"]))
            if "model" in last:
                self.detector.load_model(self.store.path("model", last["model"]))
                log.info("reloaded model %s: %s", last["model"], self.detector.classes)
        except (ValueError, FileNotFoundError) as e:
            self.last_error = f"could not reload the last model: {e}"
            log.warning("%s", self.last_error)

    # ------------------------------------------------------------------ commands (RPC thread)
    def command(self, words: list[Any]) -> str | None:
        """Answer one tokenised command; None if it is not a detector command."""
        w = [str(x) for x in words]
        head = w[0]
        if head == "train":
            return self._cmd_train(w)
        if head == "forget":
            return self._cmd_forget(w)
        if w[:2] in (["start", "refinement"], ["stop", "refinement"]):
            return self._cmd_refinement(w[0]) if len(w) == 2 else "fail usage: start refinement | stop refinement"
        if head in ("save", "load"):
            return self._cmd_file(w)
        if head == "list":
            return self._cmd_list(w)
        if head == "set":
            return self._cmd_set(w)
        return None

    def _busy(self) -> str | None:
        if self.state == "train":
            what = self._job.label if self._job is not None else (self._collector.label if self._collector else "")
            return f"fail busy: learning {what}; wait until the state is inference"
        if self._job is not None:
            return f"fail busy: {self._job.kind} in progress; wait until the state is inference"
        return None

    def _cmd_train(self, w: list[str]) -> str:
        if len(w) != 2:
            return "fail usage: train <label>"
        label = w[1]
        if not _LABEL.match(label):
            return f"fail invalid label {label!r}: use 1-64 letters, digits, '_', '.' or '-'"
        with self._lock:
            if (busy := self._busy()) is not None:
                return busy
            if self.state == "refine":
                return "fail refining: stop refinement first"
            self._collector = Collector(label, self.config.train_frames, self._buffer, self.config.min_box_px)
            self._prepared, self._n_prepared = [], 0
            self._collect_started = self.clock()
            self.state = "train"
        return f"ok collecting {self.config.train_frames} frames of {label}"

    def _cmd_forget(self, w: list[str]) -> str:
        if len(w) != 2:
            return "fail usage: forget <label> | forget all"
        with self._lock:
            if (busy := self._busy()) is not None:
                return busy
        with self._det_lock:
            try:
                if w[1] == "all":
                    self.detector.forget_all()
                else:
                    self.detector.forget(w[1])
                self._autosave()
            except ValueError as e:
                return f"fail {e}"
            classes = self.detector.classes
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)
        return "ok forgot everything" if w[1] == "all" else f"ok forgot {w[1]}"

    def _cmd_refinement(self, verb: str) -> str:
        with self._lock:
            if (busy := self._busy()) is not None:
                return busy
            if verb == "start":
                if self.state == "refine":
                    return "ok already refining"
                if not self.detector.classes:
                    return "fail no class to refine: train one first"
                self.state = "refine"
                self._refine_frames.clear()
                self._refine_samples.clear()
                return "ok refining: frames are offered for annotation"
            if self.state != "refine":
                return "fail I am not refining now"
            samples = [(img, pairs) for img, pairs in self._refine_samples.values()]
            self._refine_samples.clear()
            self._refine_frames.clear()
            if not samples:
                self.state = "inference"
                return "ok refinement stopped: no annotated frames, the model is unchanged"
            self._job = _Job("refine", "", samples, self.clock())
            self._collect_s = 0.0
            self._wake.notify_all()
            return f"ok updating the model with {len(samples)} annotated frames"

    def _cmd_file(self, w: list[str]) -> str:
        if len(w) != 3 or w[1] not in ("model", "dataset"):
            return f"fail usage: {w[0]} model <name> | {w[0]} dataset <name>"
        verb, kind, name = w
        try:
            path = self.store.path(kind, name)
        except ValueError as e:
            return f"fail {e}"
        with self._lock:
            if (busy := self._busy()) is not None:
                return busy
        with self._det_lock:
            try:
                if verb == "save":
                    (self.detector.save_model if kind == "model" else self.detector.save_dataset)(path)
                    self.store.set_last(kind, name)
                    return f"ok saved {kind} {name} ({path})"
                if kind == "model":
                    self.detector.load_model(path)
                    self.store.set_last(kind, name)
                    classes = self.detector.classes
                else:
                    self.detector.load_dataset(path)
            except FileNotFoundError:
                return f"fail no {kind} named {name!r}; saved: {', '.join(self.store.names(kind)) or 'none'}"
            except ValueError as e:
                return f"fail {e}"
        if kind == "dataset":
            with self._lock:
                self._job = _Job("retrain", name, [], self.clock())
                self._collect_s = 0.0
                self.state = "train"
                self._wake.notify_all()
            return f"ok loaded dataset {name}; retraining every class from it"
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)
        return f"ok loaded model {name}: {len(classes)} classes"

    def _cmd_list(self, w: list[str]) -> str:
        if w[1:] == ["classes"]:
            with self._det_lock:
                classes = self.detector.classes
            return "ok " + " ".join(classes) if classes else "ok (no classes)"
        if w[1:] == ["models"]:
            return (f"ok models: {', '.join(self.store.names('model')) or 'none'}; "
                    f"datasets: {', '.join(self.store.names('dataset')) or 'none'}")
        return "fail usage: list classes | list models"

    _SETTABLE = {"train_frames": "service", "train_timeout": "service", "score_threshold": "detector",
                 "nms_iou": "detector", "max_detections": "detector"}

    def _cmd_set(self, w: list[str]) -> str:
        if len(w) != 3:
            return "fail usage: set <param> <value>"
        key, text = w[1], w[2]
        if key not in self._SETTABLE:
            return f"fail unknown parameter {key!r}; settable: {', '.join(self._SETTABLE)}"
        owner = self.config if self._SETTABLE[key] == "service" else self.detector.config
        kind = type(getattr(owner, key))
        try:
            value = kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
            new = dataclasses.replace(owner, **{key: value})
        except (TypeError, ValueError) as e:
            return f"fail {key}: {e}"
        if self._SETTABLE[key] == "service":
            self.config = new
        else:
            with self._det_lock:
                self.detector.config = new
        return f"ok {key} = {value}"

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        with self._lock:
            c = self._collector
            out: dict[str, Any] = {
                "state": self.state, "last_trained": self.last_trained, "last_error": self.last_error,
                "collecting": None if c is None else {"label": c.label, "have": c.count, "need": c.target,
                                                      "refused": c.refused,
                                                      "seconds": round(self.clock() - self._collect_started, 2)},
                "busy": None if self._job is None else self._job.kind,
                "frames_in": self.frames_in, "frames_scored": self.frames_scored,
                "predict_ms": round(self.predict_ms, 1),
                "refine": {"offered": len(self._refine_frames), "annotated": len(self._refine_samples),
                           "annotations_total": self.annotations},
                "learned": [dataclasses.asdict(r) for r in self.history],
                "data_dir": str(self.store.root),
            }
        out["classes"] = self.detector.classes  # a copy of the class list: safe without the detector lock
        return out
