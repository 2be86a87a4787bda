"""The manager's behaviour: a sentence in, the other modules commanded, what the robot says out.

Why one file of about 630 lines: ``transitions`` binds every guard and action of ``fsm/manager.toml`` by name on one
model object, and the sentences, the peers' replies and the refinement bookkeeping share that state.

:class:`Dialogue` is the model of the state machine (``fsm/manager.toml``): its methods are the guards
and actions the file names. It reaches the other modules (its peers, the table :data:`PEERS`) only
through an injected :class:`Services` object (in the module: one RPC client per peer) and reads
the detector's latest output through an injected ``detections()`` callable, so it is testable alone.

Replies: :class:`Reply` ``ok`` is True when the robot did what was asked or answered the question
(also "I don't know"); False when the sentence was not understood, does not fit the current state,
names an object the detector does not know, or a module it needs failed.

Detector contract (polled in the training states, every ``poll_period`` seconds, with ``status``): the
reply is ``ok <JSON>`` with ``state`` one of ``"inference"``, ``"train"``, ``"refine"``, ``"retrain"``, and
``last_trained`` (the label of the last class trained), optionally ``classes``. After answering ``ok``
to ``train <label>`` or ``start refinement`` the detector reports ``train`` / ``refine`` until it is done,
then ``inference``: that ends the manager's training state. ``retrain`` (every class retrained after a
``load dataset``) is no training the manager asked for: the detector is busy, not in supervised training.

Refinement (Weakly-supervised train): "explore the table" starts the detector's refinement, the selector, the
tracker and the explorer (:data:`REFINEMENT_START`; a failure undoes what was started, in reverse order).
While exploring, the manager polls the detector and, round robin, the other three (``status``); the events of
``/manager/refine:i`` (:func:`on_refine`, see :mod:`r1det.manager.refinement`) make it ask for help when the
tracker asks a human, and end the exploration when the trajectory ends or fails. Ending it ("stop
refinement", the trajectory's end or failure, a refinement peer lost) stops explorer, selector and tracker,
sends the detector ``stop refinement`` and waits, in ``refinement_update``, until the detector is back in
inference with the update done; then the robot says what was added and the gaze goes home.
"""
from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from transitions import MachineError

from r1det.bus import Detections, parse_reply
from r1det.manager import refinement as rf
from r1det.manager.grammar import Grammar, humanise
from r1det.manager.machine import MachineSpec, build_machine
from r1det.manager.scene import MIN_BLOB_OVERLAP, locate, name_shown

log = logging.getLogger(__name__)


class ServiceError(RuntimeError):
    """A module did not answer (not running, or no reply in time)."""


class ServiceFailure(RuntimeError):
    """A command the manager needs failed; the message says which module and why."""


#: the modules the manager commands (its peers) → the RPC port each serves by default. A new peer is one
#: entry here; the dialogue names it in ``_ask("<peer>", ...)`` and ``--set peers=["<peer>=/port"]`` moves it.
PEERS: dict[str, str] = {
    "detector": "/detection/rpc",
    "gaze": "/gaze/rpc",
    "explorer": "/exploration/rpc",
    "selector": "/WSModule/rpc",
    "tracker": "/AnnotationsPropagator/rpc",
    "sim": "/sim/rpc",          # watched only (WATCHED)
    "blobber": "/blobber/rpc",  # watched only
}

#: "explore the table": (peer, command to start it, command to undo it), in start order; the gaze's ``stop``
#: (the explorer drives the head) follows, best effort
REFINEMENT_START: tuple[tuple[str, str, str], ...] = (
    ("detector", "start refinement", "stop refinement"),
    ("selector", "refine", "stop"),
    ("tracker", "propagate", "stop"),
    ("explorer", "start", "stop"),
)
#: the refinement peers polled while exploring (round robin; the detector is polled every time) and stopped
#: when the exploration ends, in this order, before the detector's ``stop refinement``
REFINEMENT_PEERS = ("explorer", "selector", "tracker")
#: modules whose restart spoils a teaching or an exploration, though the manager does not command them
#: (the simulator resets its scene, the gaze forgets what it tracked): polled round robin while busy, beside
#: the detector (and the refinement peers); their absence is not an error, only a new ``started`` is
WATCHED = ("sim", "blobber", "gaze")


class Services(Protocol):
    """The peers (:data:`PEERS`): ``call`` sends one command line to one and returns its reply line.

    Raise :class:`ServiceError` when the peer is not there or does not answer.
    """

    def call(self, peer: str, command: str) -> str: ...


@dataclass(frozen=True)
class Reply:
    """ok: see the module docstring; text: what the robot says."""

    ok: bool
    text: str

    @property
    def line(self) -> str:
        """The RPC reply: ``ok <text>`` or ``fail <text>``."""
        return f"{'ok' if self.ok else 'fail'} {self.text}"


@dataclass(frozen=True)
class DialogueConfig:
    """Attributes:
        width, height: image size in pixels assumed for detections that do not carry their own
            (``Detections.size`` None: senders older than the field).
        centre_radius: "what is this" takes boxes within ``centre_radius * width`` px of the centre.
        max_age: the detector's stream counts as stopped when its latest detections arrived more than
            this many seconds ago ("I cannot see anything"). Arrival, not the frame's stamp: on a busy
            machine a frame may take longer than this from the camera to its detections while the
            stream still flows.
        answer_window: "what is this" is a vote over the detections of this many seconds before the
            latest (0: the latest frame alone); see :func:`r1det.manager.scene.name_at_centre`.
        poll_period: seconds between two detector ``status`` polls in the training states (and, while
            exploring, between two polls of one of the refinement peers, round robin).
        max_poll_failures: unanswered polls in a row before the detector (or a refinement peer) is taken
            as lost.
        train_timeout: seconds in Supervised train before giving up on the detector.
        update_timeout: seconds in refinement_update before giving up waiting for the detector's update.
        blob_gap: a frame's detections are matched with the blob whose stamp is nearest, if within this
            many seconds (else the frame is answered by the centre rule).
        min_blob_overlap: a detection lies on the blob box when their intersection covers this much of the
            smaller box (:func:`r1det.manager.scene.blob_detection`).
        startup_check: seconds after start during which the manager asks the detector (once it answers)
            whether a predecessor left a teaching or an exploration running (see :meth:`Dialogue.poll`).
    """

    width: int = 320
    height: int = 240
    centre_radius: float = 0.2
    max_age: float = 2.0
    answer_window: float = 1.0
    poll_period: float = 0.5
    max_poll_failures: int = 3
    train_timeout: float = 120.0
    update_timeout: float = 600.0
    blob_gap: float = 0.5
    min_blob_overlap: float = MIN_BLOB_OVERLAP
    startup_check: float = 30.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if (self.centre_radius < 0 or self.answer_window < 0 or self.max_age <= 0 or self.poll_period < 0
                or self.train_timeout <= 0):
            raise ValueError("centre_radius, answer_window and poll_period must be >= 0; max_age and train_timeout > 0")
        if self.max_poll_failures < 1:
            raise ValueError(f"max_poll_failures must be >= 1, got {self.max_poll_failures}")
        if self.update_timeout <= 0 or self.blob_gap < 0 or not 0 < self.min_blob_overlap <= 1:
            raise ValueError("update_timeout must be > 0 s, blob_gap >= 0 s and min_blob_overlap in (0, 1]")
        if self.startup_check < 0:
            raise ValueError(f"startup_check must be >= 0 s, got {self.startup_check}")


BUSY_STATES = ("supervised_train", "weakly_supervised_train", "refinement_update")


class Dialogue:
    """Sentences → events of the state machine → module commands and the robot's words.

    Args:
        services: the modules (see :class:`Services`).
        detections: returns the latest Detections from the detector, or None if none arrived.
        recent: returns the detector's recent Detections of frames, oldest first (default: the latest alone).
        blobs: returns the recent closest-blob boxes (Detections of ``/blobExtractor/roi:o``, one box
            each), oldest first (default: none, so "what is this" is answered at the image centre).
        grammar, spec: default to the shipped ``fsm/grammar.toml`` and ``fsm/manager.toml``.
        clock: wall-clock seconds (``time.time``).
        received: the ``clock`` time the latest detections arrived, or None (then their stamp, the frame's time).
        annotate: sends an annotation command (``["select"]``, ``["label", "mug"]``, ``["add"]``,
            ``["delete"]``, ``["done"]``) to the web annotation page (default: nowhere).
    """

    #: fires an event of the state machine; added to the model by ``transitions`` (see :func:`build_machine`)
    trigger: Callable[..., bool]

    def __init__(self, services: Services, detections: Callable[[], Detections | None] = lambda: None,
                 config: DialogueConfig = DialogueConfig(), grammar: Grammar | None = None,
                 spec: MachineSpec | None = None, clock: Callable[[], float] = time.time,
                 recent: Callable[[], Sequence[Detections]] | None = None,
                 blobs: Callable[[], Sequence[Detections]] = lambda: (),
                 received: Callable[[], float | None] = lambda: None,
                 annotate: Callable[[list[str]], object] = lambda words: None) -> None:
        self.services = services
        self.annotate = annotate
        self.detections = detections
        self.recent = recent or (lambda: [d] if (d := self.detections()) is not None else [])
        self.blobs = blobs
        self.received = received
        self.config = config
        self.grammar = grammar or Grammar.load()
        self.spec = spec or MachineSpec.load()
        self.clock = clock
        missing = sorted(set(self.grammar.events) - set(self.spec.triggers))
        if missing:
            raise ValueError(f"grammar events {missing} have no transition in the state machine")
        self.training: str | None = None           # label being learned in Supervised train
        self.known: list[str] | None = None        # the detector's classes, once seen
        self.spoken: deque[str] = deque(maxlen=100)  # said but not yet taken by the module
        self.said: deque[str] = deque(maxlen=10)     # the last sentences said (in ``status``)
        self.warnings: deque[str] = deque(maxlen=10)
        self.last_reply: Reply | None = None
        self._reply: Reply | None = None
        self._since = clock()
        self._created = clock()                    # a detector state older than this was entered for a predecessor
        self._checked = False                      # the start-up check of the detector's state is done
        self._last_poll = float("-inf")
        self._poll_failures = 0
        # refinement: started peers, their poll failures, the tracker's pause, the explorer's progress, the update
        self._refining = False
        self._peer_failures = dict.fromkeys(REFINEMENT_PEERS, 0)
        self._peer_turn = 0
        self._busy_since = float("inf")            # clock() when the teaching or exploration began
        self._restarted: list[str] = []            # peers started since then (restarted), not yet acted on
        self._idle_polls = 0                       # polls in a row that found the detector not refining
        self._last_refinement: object = None      # the detector's last_refinement, as last polled
        self._last_error = ""
        self.paused: str | None = None             # the cause of the tracker's pause, while a human is asked
        self.exploration: dict | None = None       # the explorer's last step: {"step", "steps", "name"}
        self.refine_events = {"taken": 0, "ignored": 0, "bad": 0}
        self._wait: rf.UpdateWait | None = None
        self.machine = build_machine(self, self.spec)
        self.state: str

    # ------------------------------------------------------------ entry points
    def handle(self, sentence: str) -> Reply:
        """Understand ``sentence``, act, and return (and queue in :attr:`spoken`) what the robot says."""
        cmd = self.grammar.parse(sentence)
        if cmd is None:
            return self._say(Reply(False, self.grammar.not_understood(sentence)))
        return self.fire(cmd.event, **cmd.slots)

    def fire(self, event: str, **slots: str) -> Reply:
        """Fire ``event`` with ``slots`` (e.g. ``label="mug"``) and return the outcome."""
        return self._fire(event, False, slots)

    def notice(self, event: str, **slots: str) -> Reply:
        """Fire an event nobody said (a refinement event): nothing is said unless an action said something."""
        return self._fire(event, True, slots)

    def _fire(self, event: str, quiet: bool, slots: dict[str, str]) -> Reply:
        self._reply = None
        before = self.state
        try:
            self.trigger(event, **slots)
        except MachineError:
            text = self.spec.refusal(self.state, event)
            return self._say(Reply(False, self._fill(text, slots.get("label"))))
        except ServiceFailure as e:
            return self._say(Reply(False, self.phrase("service_failed", why=str(e))))
        if self.state != before:
            self._since = self.clock()
            self._poll_failures = 0
            if before == "inference":  # a restart while idle spoils nothing: watch from here
                self._busy_since = self.clock()
                self._restarted.clear()
                self._checked = True  # the detector's state is this manager's own from now on
        if quiet and self._reply is None:
            return Reply(True, "")
        return self._say(self._reply or Reply(True, "ok"))

    def on_refine(self, values: list) -> None:
        """A Bottle of ``/manager/refine:i`` (see :mod:`r1det.manager.refinement`). Events outside the
        exploration (a late resume) are ignored; bad ones are dropped; both are counted."""
        try:
            ev = rf.parse_refine_event(list(values))
        except ValueError as e:
            self.refine_events["bad"] += 1
            self.warnings.append(f"refine event dropped: {e}")
            return
        if self.state != "weakly_supervised_train":
            self.refine_events["ignored"] += 1
            return
        self.refine_events["taken"] += 1
        if ev.kind == "step":
            self.exploration = {"step": ev.step, "steps": ev.steps, "name": ev.name}
        elif ev.kind == "pause":
            self.notice("tracker_paused", cause=ev.text)
        elif ev.kind == "resume":
            self.notice("tracker_resumed")
        elif ev.kind == "unanswered":
            self.notice("annotation_unanswered", why=ev.text)
        elif ev.kind == "finished":
            self.notice("exploration_finished")
        else:
            self.notice("exploration_failed", why=ev.text)

    def poll(self) -> None:
        """Periodic work: in a training state, ask the detector whether it is done (see module doc); while
        exploring, also one refinement peer (round robin) whether it is still there. Right after start, in
        inference, the start-up check instead (:meth:`_check_unfinished`)."""
        busy = self.state in BUSY_STATES
        if not busy and self._checked:
            return
        now = self.clock()
        if now - self._last_poll < self.config.poll_period:
            return
        self._last_poll = now
        if not busy:
            self._check_unfinished(now)
            return
        if self.state == "supervised_train" and now - self._since > self.config.train_timeout:
            self.warnings.append(f"training {self.training} took over {self.config.train_timeout:g} s")
            self.fire("training_finished", last_trained="")
            return
        if self.state == "refinement_update" and now - self._since > self.config.update_timeout:
            self.warnings.append(f"the update took over {self.config.update_timeout:g} s")
            self.fire("refinement_finished", outcome="timeout")
            return
        try:
            info = self._detector_status()
        except (ServiceError, ValueError) as e:
            self._poll_failures += 1
            self.warnings.append(f"detector status: {e}")
            if self._poll_failures >= self.config.max_poll_failures:
                self.fire("detector_lost")
            return
        self._poll_failures = 0
        if self._restarted and self.state != "refinement_update":
            self.fire("peer_restarted", module=self._restarted.pop(0))
            return
        if isinstance(info.get("classes"), list):
            self.known = [str(c) for c in info["classes"]]
        if self.state == "supervised_train":
            if info.get("state") == "inference":
                self.fire("training_finished", last_trained=str(info.get("last_trained") or ""))
            else:
                self._poll_peer(WATCHED)
        elif self.state == "weakly_supervised_train":
            self._note_refinement(info)
            # restarted, or stopped by someone else; not one stale reply of before `start refinement`
            self._idle_polls = self._idle_polls + 1 if info.get("state") == "inference" else 0
            if self._idle_polls >= self.config.max_poll_failures:
                self.fire("exploration_failed", why="the detector is not refining any more")
            else:
                self._poll_peer()
        elif self._wait is not None and (out := rf.update_outcome(self._wait, info)) is not None:
            self.fire("refinement_finished", outcome=out.kind, images=str(out.images),
                      human="" if out.human is None else str(out.human), why=out.why)

    def _check_unfinished(self, now: float) -> None:
        """Once, at start-up: a teaching or an exploration the detector began before this manager started was
        left by a manager that died (killed, crashed; the launcher restarted this one). Nobody watches it now,
        so the robot ends it safely and says so: an exploration is stopped and the model updated with what it
        gathered (``orphaned_refinement``), a teaching cancelled (``orphaned_teaching``). Asked every poll until
        the detector answers, for ``startup_check`` seconds; a detector without ``state_since`` is left alone."""
        if now - self._created > self.config.startup_check:
            self._checked = True
            return
        try:
            info = self._detector_status()
        except (ServiceError, ValueError):
            return  # not up yet: asked again at the next poll
        self._checked = True
        since = info.get("state_since")
        if not isinstance(since, (int, float)) or since >= self._created:
            return
        if info.get("state") == "refine":
            self.fire("orphaned_refinement")
        elif info.get("state") == "train":
            collecting = info.get("collecting")
            label = collecting.get("label") if isinstance(collecting, dict) else None
            self.fire("orphaned_teaching", label=str(label or "object"))

    def _note_refinement(self, info: dict) -> None:
        """Keep the detector's last update record and error: what "newer" is measured against."""
        if "last_refinement" in info:
            self._last_refinement = info["last_refinement"]
        self._last_error = str(info.get("last_error") or "")

    def _poll_peer(self, peers: tuple[str, ...] = REFINEMENT_PEERS + WATCHED) -> None:
        """``status`` of the next of ``peers``; for a refinement peer ``max_poll_failures`` in a row ->
        ``peer_lost`` (a watched one may be absent); a new ``started`` is noted (see :meth:`_status`)."""
        peer = peers[self._peer_turn % len(peers)]
        self._peer_turn += 1
        try:
            self._status(peer)
        except (ServiceError, ValueError) as e:
            if peer not in self._peer_failures:
                return
            self._peer_failures[peer] += 1
            self.warnings.append(f"{peer} status: {e}")
            if self._peer_failures[peer] >= self.config.max_poll_failures:
                self.fire("peer_lost", module=peer)
            return
        self._peer_failures[peer] = 0

    def take_spoken(self) -> list[str]:
        """Everything said since the last call (oldest first)."""
        out = list(self.spoken)
        self.spoken.clear()
        return out

    def status(self) -> dict:
        return {"state": self.state, "training": self.training, "known": self.known,
                "last_reply": None if self.last_reply is None else self.last_reply.line,
                "said": list(self.said), "warnings": list(self.warnings), "paused": self.paused,
                "exploration": self.exploration,
                "refine_events": dict(self.refine_events)}

    # ------------------------------------------------------------ helpers
    def phrase(self, key: str, obj: str | None = None, **values: str) -> str:
        return self._fill(self.spec.phrase(key), obj, **values)

    def _fill(self, template: str, obj: str | None, **values: str) -> str:
        words = {"object": humanise(obj or "object"), "training": humanise(self.training or "object"), **values}
        return template.format_map(words)

    def _say(self, reply: Reply) -> Reply:
        self.spoken.append(reply.text)
        self.said.append(reply.text)
        self.last_reply = reply
        return reply

    def _ok(self, key: str, obj: str | None = None, **values: str) -> None:
        self._reply = Reply(True, self.phrase(key, obj, **values))

    def _ask(self, service: str, command: str, required: bool = True) -> str:
        """Send ``command`` to ``service``; the text after ``ok``. A failure raises
        :class:`ServiceFailure` when ``required``, otherwise it is logged and kept in :attr:`warnings`."""
        try:
            reply = parse_reply(self.services.call(service, command))
        except ServiceError as e:
            why = f"the {service} is not running ({e})"
        else:
            if reply.ok:
                return reply.text
            why = f"the {service} refused '{command}': {reply.text.strip()}"
        if required:
            raise ServiceFailure(why)
        log.warning("%s", why)
        self.warnings.append(why)
        return ""

    def _try(self, service: str, command: str) -> tuple[bool, str]:
        """(ok, text after ok/fail, or why the module did not answer); never raises."""
        try:
            reply = parse_reply(self.services.call(service, command))
        except ServiceError as e:
            return False, f"the {service} is not running ({e})"
        return reply.ok, reply.text.strip()

    def _detector_status(self) -> dict:
        return self._status("detector")

    def _status(self, peer: str) -> dict:
        """The ``ok <JSON>`` of ``status``; ServiceError (no answer) or ValueError (another reply)."""
        line = self.services.call(peer, "status")
        reply = parse_reply(line)
        if not reply.ok or not reply.text:
            raise ValueError(f"status reply {line[:80]!r}")
        info = reply.json()
        if not isinstance(info, dict):
            raise ValueError("status reply is not a JSON object")
        # the module runtime's start (time.time() of its process): later than the teaching's or exploration's
        # start, it was restarted meanwhile (the modules and the manager share a clock: one machine, or NTP)
        started = info.get("started")
        if isinstance(started, (int, float)) and not isinstance(started, bool) and started > self._busy_since \
                and peer not in self._restarted:
            self._restarted.append(peer)
        return info

    def _fresh(self) -> Detections | None:
        """The latest detections if recent enough; updates :attr:`known` from any detections."""
        dets = self.detections()
        if dets is None:
            return None
        self.known = list(dets.classes)
        arrived = self.received()
        return dets if self.clock() - (dets.stamp if arrived is None else arrived) <= self.config.max_age else None

    # ------------------------------------------------------------ guards (named in fsm/manager.toml)
    def knows_label(self, label: str = "", **_) -> bool:
        """False (and the reply "I don't know the X") when the detector's classes are known and lack it."""
        self._fresh()
        if self.known is None or label in self.known:
            return True
        self._reply = Reply(False, self.phrase("unknown_label", label))
        return False

    def learned_label(self, last_trained: str = "", **_) -> bool:
        return bool(self.training) and last_trained == self.training

    # ------------------------------------------------------------ actions (named in fsm/manager.toml)
    def start_training(self, label: str, **_) -> None:
        self._ask("detector", f"train {label}")
        self._ask("gaze", "track-blob", required=False)
        self.training = label
        self._ok("train", label)

    def announce_learned(self, **_) -> None:
        label, self.training = self.training, None
        if self.known is not None and label is not None and label not in self.known:
            self.known.append(label)
        # the gaze keeps tracking the blob: the person still holds the object, and "what is this" about it
        # is answered at the image centre (measured: `r1det bench naming --head`, docs/benchmarks.md)
        self._ok("learned", label)

    def announce_not_learned(self, **_) -> None:
        label, self.training = self.training, None
        self._ask("gaze", "home", required=False)
        self._reply = Reply(False, self.phrase("not_learned", label))

    def forget_label(self, label: str, **_) -> None:
        self._ask("detector", f"forget {label}")
        if self.known is not None and label in self.known:
            self.known.remove(label)
        self._ok("forget", label)

    def forget_everything(self, **_) -> None:
        self._ask("detector", "forget all")
        self.known = [] if self.known is not None else None
        self._ok("forget_all")

    def start_refinement(self, **_) -> None:
        started: list[tuple[str, str]] = []
        for peer, command, undo in REFINEMENT_START:
            try:
                self._ask(peer, command)
            except ServiceFailure:
                for done, cancel in reversed(started):  # undo what was started, best effort
                    self._ask(done, cancel, required=False)
                raise
            started.append((peer, undo))
        self._ask("gaze", "stop", required=False)  # the explorer drives the head now
        self._refining = True
        self._peer_failures = dict.fromkeys(REFINEMENT_PEERS, 0)
        self._idle_polls = 0
        self.paused, self.exploration, self._wait = None, None, None
        self._last_refinement, self._last_error = None, ""
        self._ok("explore")

    def ask_for_help(self, cause: str = "", **_) -> None:
        """The tracker asked a human: said once per pause (a repeated pause says nothing)."""
        if self.paused is None:
            self._ok("not_sure")
            self.paused = cause or "asked"

    def note_resumed(self, **_) -> None:
        self.paused = None

    def say_unanswered(self, why: str = "", **_) -> None:
        """The web annotator's request timed out: the robot says so (the tracker resumes on its own)."""
        self._ok("unanswered", why=why or "nobody annotated the image")

    def finish_on_request(self, **_) -> None:
        self._finish(self.phrase("stop_refinement"))

    def finish_on_trajectory_end(self, **_) -> None:
        self._finish(self.phrase("explored"))

    def finish_on_exploration_failure(self, why: str = "", **_) -> None:
        self._finish(self.phrase("explore_failed", why=why or "no reason given"))

    def finish_on_peer_lost(self, module: str = "", **_) -> None:
        self._finish(self.phrase("peer_lost", module=module))

    def finish_on_peer_restarted(self, module: str = "", **_) -> None:
        self._finish(self.phrase("peer_restarted", module=module))

    def finish_orphaned_refinement(self, **_) -> None:
        """Restarted while a predecessor's exploration runs: ended like any other (peers stopped, the update)."""
        self._finish(self.phrase("restarted_exploring"))

    def cancel_orphaned_teaching(self, label: str = "", **_) -> None:
        """Restarted while a predecessor's teaching runs: the detector stops collecting, the head goes home."""
        self._ask("detector", "cancel", required=False)
        self._ask("gaze", "home", required=False)
        self._ok("restarted_training", label)

    def abandon_training(self, module: str = "", **_) -> None:
        """A module the teaching needs restarted (killed, crashed): the detector stops collecting, the head
        goes home, and the robot says why; the object can be taught again."""
        self._ok("peer_restarted_training", self.training, module=module)
        self._ask("detector", "cancel", required=False)  # a restarted detector is not learning: refused, fine
        self._ask("gaze", "home", required=False)
        self.training = None

    def _finish(self, cause: str) -> None:
        """End the exploration (best effort: explorer, selector and tracker stopped), ask the detector for the
        update, and say ``cause`` and what the update takes; the machine then waits in refinement_update."""
        for peer in REFINEMENT_PEERS:
            self._ask(peer, "stop", required=False)
        try:  # what the update is measured against (the race: see r1det.manager.refinement)
            self._note_refinement(self._detector_status())
        except (ServiceError, ValueError) as e:
            self.warnings.append(f"detector status before the update: {e}")
        ok, text = self._try("detector", "stop refinement")
        frames = rf.stop_reply_frames(text) if ok else None
        if not ok:
            self.warnings.append(f"stop refinement: {text}")
        expect = ok and frames != 0
        if ok:
            why = ""
        elif text.startswith("the detector"):  # not running
            why = text
        else:
            why = f"the detector refused 'stop refinement': {text}"
        self._wait = rf.UpdateWait(expect, frames, self._last_refinement, self._last_error, why)
        self._refining, self.paused = False, None
        if expect and frames:
            self._ok("updating", cause=cause, frames=str(frames))
        elif expect:
            self._ok("updating_some", cause=cause)
        else:
            self._reply = Reply(True, cause)

    def announce_refined(self, outcome: str = "", images: str = "", human: str = "", why: str = "", **_) -> None:
        self._wait = None
        self._ask("gaze", "home", required=False)
        if outcome == "updated" and human:
            self._ok("updated", images=images, human=human)
        elif outcome == "updated":
            self._ok("updated_total", images=images)
        elif outcome == "unchanged":
            self._ok("unchanged")
        elif outcome == "timeout":
            self._reply = Reply(False, self.phrase("update_unconfirmed", seconds=f"{self.config.update_timeout:g}"))
        else:
            self._reply = Reply(False, self.phrase("update_failed", why=why or "the detector gave no reason"))

    def announce_detector_lost(self, **_) -> None:
        self.training, self._wait, self.paused = None, None, None
        if self._refining:
            for peer in REFINEMENT_PEERS:
                self._ask(peer, "stop", required=False)
            self._refining = False
        self._ask("gaze", "home", required=False)
        self._reply = Reply(False, self.phrase("detector_lost"))

    def describe_shown(self, **_) -> None:
        """"What is this": the detection on the closest blob (the object shown), voted over the last
        ``answer_window`` s; frames with no blob near in time are answered at the image centre."""
        dets = self._fresh()
        if dets is None:
            self._reply = Reply(False, self.phrase("see_nothing"))
            return
        width, height = dets.size or (self.config.width, self.config.height)
        since = dets.stamp - self.config.answer_window
        frames = [d for d in self.recent() if since <= d.stamp <= dets.stamp and d.size == dets.size] or [dets]
        label = name_shown([(d.boxes, d.scores, d.labels) for d in frames],
                           self._blob_boxes(frames, dets, (width, height)), width, height,
                           self.config.centre_radius, self.config.min_blob_overlap)
        if label is None:
            self._ok("dont_know")
        else:
            self._ok("it_is", label)

    def _blob_boxes(self, frames: Sequence[Detections], latest: Detections,
                    size: tuple[int, int]) -> list[np.ndarray | None]:
        """Per frame the box of the blob nearest in time (within ``blob_gap`` s), scaled to the frames'
        ``size`` (width, height pixels) when the blob's image had another; all None when no blob is younger
        than ``max_age`` before the latest detections."""
        blobs = [b for b in self.blobs() if len(b.labels) >= 1
                 and b.stamp >= latest.stamp - self.config.max_age]
        out: list[np.ndarray | None] = []
        for d in frames:
            near = min(blobs, key=lambda b: abs(b.stamp - d.stamp), default=None)
            if near is None or abs(near.stamp - d.stamp) > self.config.blob_gap:
                out.append(None)
                continue
            box = np.asarray(near.boxes, np.float32).reshape(-1, 4)[0]
            if near.size and near.size != size:  # another camera resolution: scale to the frame
                box = box * np.array([size[0] / near.size[0], size[1] / near.size[1]] * 2, np.float32)
            out.append(box)
        return out

    def locate_label(self, label: str, **_) -> None:
        dets = self._fresh()
        place = None
        if dets is not None:
            width = (dets.size or (self.config.width, self.config.height))[0]
            place = locate(dets.boxes, dets.scores, dets.labels, label, width)
        if place is None:
            self._ok("cannot_see", label)
        elif place == "centre":
            self._ok("where_centre", label)
        else:
            self._ok("where", label, place=place)

    def gaze_at_label(self, label: str, **_) -> None:
        self._ask("gaze", f"look {label}")
        self._ok("look_at", label)

    def gaze_around(self, **_) -> None:
        self._ask("gaze", "look-around")
        self._ok("look_around")

    def gaze_home(self, **_) -> None:
        self._ask("gaze", "home")
        self._ok("go_home")

    # ------------------------------------------------------------ annotation by voice, on the web page
    def page_select(self, **_) -> None:
        self._page(["select"], "page_select")

    def page_label(self, label: str, **_) -> None:
        self._page(["label", label], "page_label", label)

    def page_add(self, **_) -> None:
        self._page(["add"], "page_add")

    def page_delete(self, **_) -> None:
        self._page(["delete"], "page_delete")

    def page_done(self, **_) -> None:
        self._page(["done"], "page_done")

    def _page(self, words: list[str], phrase: str, obj: str | None = None) -> None:
        self.annotate(words)
        self._ok(phrase, obj)

    def say_goodbye(self, **_) -> None:
        self._ask("gaze", "home", required=False)
        self._ok("goodbye")
