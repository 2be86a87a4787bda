"""The detector's behaviour behind ``r1det module detector``, without Zenoh. The module connects ports to
``on_*``, runs ``work`` on its worker thread, answers RPC with ``command`` / ``status`` and draws ``outputs.drawn``.
Why one file of about 420 lines: it is the one place where the ports', the RPC's and the worker's threads meet
the two locks; the parts it routes to (sessions, states, files, journal) live in their own files.

This class routes to the parts: the states and what each command may do in each are ``fsm/detector.toml``
(:mod:`~r1det.detection.service.states`; ``status()["state"]`` is what the manager reads, see
``r1det/manager/dialogue.py``); ``train <label>`` is a :class:`~r1det.detection.service.teaching_session.
TeachingSession` (blob boxes paired with frames by ``seq``, features extracted while collecting, the class
trained, the state back to ``inference`` with ``last_trained = label``; ``train_timeout`` s without enough
frames aborts it); ``start refinement`` .. ``stop refinement`` is a :class:`~r1det.detection.service.refinement.
RefinementSession` (scored frames offered, annotations in, features extracted as they arrive, then the
touched classes retrained); ``load dataset`` retrains every class (state ``retrain``); files are
:mod:`~r1det.detection.service.persistence` (``last`` reloaded at start and saved after each change).

Threads: ``on_*`` are called by the ports' threads, ``command`` by the RPC thread and ``work`` by one
worker thread; the detector itself is used only under ``self._det_lock``, the states under ``self._lock``.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.detection.online.detector import DetectionResult, OnlineDetector
from r1det.detection.service import persistence
from r1det.detection.service.commands import HELP, DetectorCommand, parse
from r1det.detection.service.config import DetectorServiceConfig
from r1det.detection.service.refinement import REFUSALS, RefinementSession, human_images
from r1det.detection.service.states import DetectorSpec, DetectorStates
from r1det.detection.service.store import ModelStore
from r1det.detection.service.teaching import FrameBuffer
from r1det.detection.service.teaching_session import TeachingSession, TrainRecord

log = logging.getLogger(__name__)


@dataclass
class Outputs:
    """Where results go (the module binds these to ports).

    detections(image_seq, stamp, dets, classes): every scored frame, and once after each change of classes
        (image_seq -1, no boxes). drawn(image_seq, stamp, rgb, dets): every scored frame and its detections,
        to draw (only while ``wants_drawn()``). refine(image_seq, stamp, rgb, dets): a frame offered for
        annotation in the refine state.
    """

    detections: Callable[[int, float, DetectionResult, list[str]], None] = lambda *a: None
    drawn: Callable[[int, float, np.ndarray, DetectionResult], None] = lambda *a: None
    refine: Callable[[int, float, np.ndarray, DetectionResult], None] = lambda *a: None
    wants_drawn: Callable[[], bool] = lambda: True


@dataclass
class _Job:
    """Work for the worker: "train" (a collected teaching), "refine" (a finished round) or "retrain"."""

    kind: str
    label: str = ""  # the class taught, or the dataset retrained from
    teaching: TeachingSession | None = None
    refinement: RefinementSession | None = None


class DetectorService:
    """Commands and states of the detector (see the module docstring).

    Args:
        detector: the on-line detector (its extractor included).
        store: where models and datasets are saved.
        config: behaviour settings.
        outputs: where results are published.
        clock: monotonic seconds.
        states: the state machine's data (default: the shipped ``fsm/detector.toml``).
    """

    COMMANDS = HELP

    def __init__(self, detector: OnlineDetector, store: ModelStore,
                 config: DetectorServiceConfig | None = None, outputs: Outputs | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 states: DetectorSpec | None = None) -> None:
        self.detector = detector
        self.store = store
        self.config = config or DetectorServiceConfig()
        self.outputs = outputs or Outputs()
        self.clock = clock
        self.last_trained = ""
        self.last_error = ""
        self.history: list[TrainRecord] = []
        self.frames_in = 0
        self.frames_scored = 0
        self.predict_ms = 0.0
        self.annotations = 0
        self.refused: dict[str, int] = dict.fromkeys(REFUSALS, 0)  # annotations refused, by reason
        self.last_refinement: dict[str, Any] | None = None         # what the last update added
        self.rounds = 0                                             # refinement updates finished
        self._states = DetectorStates(states)
        self._buffer = FrameBuffer(self.config.frame_buffer)
        self._teaching: TeachingSession | None = None      # from `train <label>` until trained or timed out
        self._refinement: RefinementSession | None = None  # from `start refinement` to `stop refinement`
        self._closing: RefinementSession | None = None     # after `stop refinement`, for `refine_grace` s
        self._grace_until = 0.0
        self._job: _Job | None = None                      # set while the worker runs it (busy)
        self._latest: tuple[int, float, np.ndarray] | None = None
        self._lock = threading.Lock()        # states, latest frame, sessions, job
        self._det_lock = threading.Lock()    # the detector
        self._wake = threading.Condition(self._lock)
        self.recovered: dict[str, Any] = {}  # what start-up found of a round a kill cut short
        if self.config.autoload:
            self.last_error = persistence.autoload(detector, store)
            self._recover()

    def _recover(self) -> None:
        """A journal left by a killed round: its annotations update the model now (state refine_update)."""
        session, self.recovered = persistence.recover(self.detector, self.store, self.config.refine_buffer)
        if session is not None:
            self._states.fire("recover")
            self._job = _Job("refine", refinement=session)

    @property
    def state(self) -> str:
        """The state the status reports (``inference``, ``train``, ``refine`` or ``retrain``)."""
        with self._lock:
            return self._states.report

    # ------------------------------------------------------------------ inputs (port threads)
    def on_image(self, seq: int, stamp: float, image: np.ndarray) -> None:
        """A new RGB frame uint8 [H, W, 3]."""
        self._buffer.put(seq, image)
        with self._lock:
            self.frames_in += 1
            self._latest = (seq, stamp, image)
            teaching = self._teaching
            self._wake.notify_all()
        if teaching is not None and not teaching.collected:
            teaching.add_image(seq, image)
            self._check_collected(teaching)

    def on_box(self, image_seq: int, box: np.ndarray) -> None:
        """An automatic box (the blob's) measured on frame ``image_seq``; used in the train state only."""
        with self._lock:
            teaching = self._teaching
        if teaching is not None and not teaching.collected:
            teaching.add_box(image_seq, box)
            self._check_collected(teaching)

    def on_annotation(self, image_seq: int, boxes: np.ndarray, labels: list[str],
                      image: np.ndarray | None = None, annotator: str = "") -> bool:
        """Boxes [K, 4] (xyxy pixels) and K labels given by ``annotator`` for a frame offered in the refine
        state (or carried as ``image``), also within ``refine_grace`` s after ``stop refinement``. False if it
        cannot be used: it is counted in the status's ``refine.refused`` by reason and logged."""
        with self._lock:
            session = self._refinement if self._states.offers else None
            if session is None and self._closing is not None and self.clock() < self._grace_until:
                session = self._closing
            why = "not_refining" if session is None else session.annotate(image_seq, boxes, labels, image, annotator)
            if why is None:
                self.annotations += 1
                self._wake.notify_all()
                return True
            self.refused[why] += 1
        log.info("annotation of frame %d by %s refused: %s (labels %s)", image_seq, annotator or "?", why, labels)
        return False

    def _check_collected(self, teaching: TeachingSession) -> None:
        with self._lock:
            if self._teaching is teaching and teaching.take_collected(self.clock()):
                self._states.fire("collected")
                self._job = _Job("train", teaching.label, teaching=teaching)
                self._wake.notify_all()

    # ------------------------------------------------------------------ worker
    def work(self, timeout: float = 0.2) -> bool:
        """One step of the worker thread: run a pending job, extract a batch of annotated frames, score the
        newest frame, or extract a batch of teaching frames. False if idle."""
        with self._lock:
            self._check_timeout()
            self._check_grace()
            idle = self._job is None and self._annotated_batch() is None
            if idle and (self._latest is None or not self._states.scores):
                self._wake.wait(timeout)  # woken by a frame, an annotation, a finished collection or a command
            job = self._job  # stays visible (busy) until done
            refinement = self._annotated_batch()
            latest = None
            if job is None and refinement is None and self._states.scores:
                latest, self._latest = self._latest, None
            teaching = self._teaching
        if job is not None:
            self._run_job(job)
            return True
        if refinement is not None and refinement.prepare_some(self.detector, self._det_lock):
            return True
        if latest is not None:
            self._score(*latest)
            return True
        if teaching is not None and not teaching.collected:
            return teaching.prepare_some(self.detector, self._det_lock)
        return False

    def _annotated_batch(self) -> RefinementSession | None:
        """Under the lock: the refinement session if a full batch of its annotated frames awaits extraction."""
        r = self._refinement if self._states.offers else None
        return r if r is not None and r.pending() >= self.detector.config.extract_batch_size else None

    def _check_grace(self) -> None:
        """Under the lock: once ``refine_grace`` s have passed since ``stop refinement``, start the update."""
        if self._closing is not None and self.clock() >= self._grace_until:
            self._job = _Job("refine", refinement=self._closing)
            self._closing = None

    def _check_timeout(self) -> None:
        """Under the lock: abort a teaching whose frames did not come within ``train_timeout``."""
        t = self._teaching
        if t is not None and t.timed_out(self.clock(), self.config.train_timeout):
            self._teaching = None
            self._states.fire("timed_out")
            c = t.collector
            self.last_error = (f"teaching {t.label} timed out after {self.config.train_timeout:g} s "
                               f"with {c.count}/{c.target} frames")
            log.warning("%s", self.last_error)

    def _score(self, seq: int, stamp: float, image: np.ndarray) -> None:
        t0 = time.perf_counter()
        with self._det_lock:
            dets = self.detector.predict(image)
            classes = self.detector.classes
        self.predict_ms = 1000 * (time.perf_counter() - t0)
        self.frames_scored += 1
        self.outputs.detections(seq, stamp, dets, classes)
        if self.outputs.wants_drawn():
            self.outputs.drawn(seq, stamp, image, dets)
        with self._lock:
            refinement = self._refinement if self._states.offers else None
            if refinement is not None:
                refinement.offer(seq, image)
        if refinement is not None:
            self.outputs.refine(seq, stamp, image, dets)

    def _run_job(self, job: _Job) -> None:
        t0 = time.perf_counter()
        label = job.label
        try:
            with self._det_lock:
                if job.teaching is not None:
                    job.teaching.train(self.detector)
                elif job.refinement is not None:
                    self.detector.refine_prepared(job.refinement.frames(self.detector))
                else:
                    self.detector.retrain()
                classes = self.detector.classes
                persistence.autosave(self.detector, self.store, self.config.autosave_dataset, job.refinement)
            error = ""
        except (ValueError, RuntimeError, OSError) as e:
            error = f"{job.kind} {label} failed: {e}".replace("  ", " ")
            log.error("%s", error)
            with self._det_lock:
                classes = self.detector.classes
        if job.refinement is not None:  # saved, or failed and reported: the journal is done with
            persistence.retire_round(job.refinement)
        train_s = time.perf_counter() - t0
        with self._lock:
            self._job = None
            if job.teaching is not None and self._teaching is job.teaching:
                self._teaching = None
            self._states.fire("finished")
            self.last_error = error
            if job.teaching is not None and not error:
                self.last_trained = label
                self.history.append(job.teaching.record(train_s))
            elif job.kind == "refine":
                if not error:
                    self.last_trained = ""
                self.rounds += 1
                by = job.refinement.by_annotator() if job.refinement is not None else {}
                self.last_refinement = {"round": self.rounds, "images": sum(by.values()), "by": by,
                                        "human": human_images(by), "error": error, "seconds": round(train_s, 2),
                                        "recovered": job.refinement is not None and job.refinement.recovered}
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)  # the new class list

    # ------------------------------------------------------------------ commands (RPC thread)
    def command(self, words: list[Any]) -> str | None:
        """Answer one tokenised command; None if it is not a detector command."""
        cmd = parse(words)
        if not isinstance(cmd, DetectorCommand):
            return cmd
        if cmd.event == "list":
            return self._cmd_list(*cmd.args)
        if cmd.event == "train":
            return self._cmd_train(*cmd.args)
        if cmd.event == "cancel":
            return self._cmd_cancel()
        if cmd.event in ("forget", "forget_all"):
            return self._cmd_forget(cmd.args[0] if cmd.args else "all")
        if cmd.event in ("start_refinement", "stop_refinement"):
            return self._cmd_refinement(cmd.event)
        return self._cmd_file(cmd)

    def _refused(self, event: str, move: bool = True, **facts: Any) -> str | None:
        """Under the lock: None if the states allow ``event`` (taken if ``move``), else the ``fail`` reply."""
        label = self._teaching.label if self._teaching is not None else ""
        text = (self._states.fire if move else self._states.refusal)(event, label, **facts)
        return None if text is None else f"fail {text}"

    def _cmd_train(self, label: str) -> str:
        with self._lock:
            if (refused := self._refused("train")) is not None:
                return refused
            self._teaching = TeachingSession(label, self.config.train_frames, self._buffer, self.config.min_box_px,
                                             self.clock(), stride=self.config.train_stride)
        return f"ok collecting {self.config.train_frames} frames of {label}"

    def _cmd_cancel(self) -> str:
        with self._lock:
            teaching = self._teaching
            if teaching is not None and teaching.collected:  # training already runs: let it finish
                return f"fail busy: {teaching.label} is being trained; wait until the state is inference"
            if (refused := self._refused("cancel")) is not None:
                return refused
            self._teaching = None
            self.last_error = f"teaching {teaching.label if teaching else ''} cancelled".replace("  ", " ")
        return f"ok stopped learning {teaching.label if teaching else ''}".rstrip()

    def _cmd_forget(self, label: str) -> str:
        with self._lock:
            if (refused := self._refused("forget_all" if label == "all" else "forget")) is not None:
                return refused
        with self._det_lock:
            try:
                if label == "all":
                    self.detector.forget_all()
                else:
                    self.detector.forget(label)
                persistence.autosave(self.detector, self.store, self.config.autosave_dataset)
            except ValueError as e:
                return f"fail {e}"
            except OSError as e:  # forgotten in memory, not on disk: say so
                return f"fail forgot {label}, but could not save the model: {e}"
            classes = self.detector.classes
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)
        return "ok forgot everything" if label == "all" else f"ok forgot {label}"

    def _cmd_refinement(self, event: str) -> str:
        with self._lock:
            if event == "start_refinement":
                was = self._states.state
                if (refused := self._refused("start_refinement", classes=len(self.detector.classes))) is not None:
                    return refused
                if was == self._states.state:
                    return "ok already refining"
                journal = persistence.new_journal(self.store) if self.config.journal else None
                self._refinement = RefinementSession(self.config.refine_buffer, journal)
                return "ok refining: frames are offered for annotation"
            session = self._refinement
            n = session.status()["annotated"] if session is not None else 0
            if (refused := self._refused("stop_refinement", annotations=n)) is not None:
                return refused
            self._refinement = None
            if session is None or not n:
                if session is not None:
                    persistence.retire_round(session)
                return "ok refinement stopped: no annotated frames, the model is unchanged"
            # annotations still in flight (sent before the stop) are taken for refine_grace s, then the update
            self._closing, self._grace_until = session, self.clock() + self.config.refine_grace
            self._check_grace()
            self._wake.notify_all()
            return f"ok updating the model with {n} annotated frames"

    def _cmd_file(self, cmd: DetectorCommand) -> str:
        event = cmd.event
        with self._lock:
            if (refused := self._refused(event, move=False)) is not None:
                return refused
        if event == "save":
            with self._det_lock:
                return persistence.save(self.detector, self.store, *cmd.args)
        kind, name = event.removeprefix("load_"), cmd.args[0]
        with self._det_lock:
            if (failed := persistence.load(self.detector, self.store, kind, name)) is not None:
                return failed
            classes = self.detector.classes
        if kind == "dataset":
            with self._lock:
                self._states.fire(event)
                self._refinement = None
                self._job = _Job("retrain", name)
                self._wake.notify_all()
            return f"ok loaded dataset {name}; retraining every class from it"
        self.outputs.detections(-1, time.time(), DetectionResult.empty(), classes)
        return f"ok loaded model {name}: {len(classes)} classes"

    def _cmd_list(self, what: str) -> str:
        if what == "models":
            return persistence.listing(self.store)
        with self._det_lock:
            classes = self.detector.classes
        return "ok " + " ".join(classes) if classes else "ok (no classes)"

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        with self._lock:
            t, r = self._teaching, self._refinement
            out: dict[str, Any] = {
                "state": self._states.report, "state_since": round(self._states.since, 3),
                "last_trained": self.last_trained, "last_error": self.last_error,
                "collecting": None if t is None else t.status(self.clock),
                "busy": self._job.kind if self._job is not None else "refine" if self._closing is not None else None,
                "frames_in": self.frames_in, "frames_scored": self.frames_scored,
                "predict_ms": round(self.predict_ms, 1),
                "refine": {**(r.status() if r is not None else {"offered": 0, "annotated": 0}),
                           "annotations_total": self.annotations, "refused": dict(self.refused),
                           "by": r.by_annotator() if r is not None else {}},
                "last_refinement": self.last_refinement, "recovered": self.recovered,
                "learned": [dataclasses.asdict(rec) for rec in self.history],
                "data_dir": str(self.store.root),
            }
        out["classes"] = self.detector.classes  # a copy of the class list: safe without the detector lock
        return out
