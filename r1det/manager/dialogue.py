"""The manager's behaviour: a sentence in, the other modules commanded, what the robot says out.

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
"""
from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from transitions import MachineError

from r1det.bus import Detections, parse_reply
from r1det.manager.grammar import Grammar, humanise
from r1det.manager.machine import MachineSpec, build_machine
from r1det.manager.scene import locate, name_at_centre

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
}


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
        max_age: detections older than this (seconds, by their stamp) are not "seen now".
        answer_window: "what is this" is a vote over the detections of this many seconds before the
            latest (0: the latest frame alone); see :func:`r1det.manager.scene.name_at_centre`.
        poll_period: seconds between two detector ``status`` polls in the training states.
        max_poll_failures: unanswered polls in a row before the detector is taken as lost.
        train_timeout: seconds in Supervised train before giving up on the detector.
    """

    width: int = 320
    height: int = 240
    centre_radius: float = 0.2
    max_age: float = 2.0
    answer_window: float = 1.0
    poll_period: float = 0.5
    max_poll_failures: int = 3
    train_timeout: float = 120.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if (self.centre_radius < 0 or self.answer_window < 0 or self.max_age <= 0 or self.poll_period < 0
                or self.train_timeout <= 0):
            raise ValueError("centre_radius, answer_window and poll_period must be >= 0; max_age and train_timeout > 0")
        if self.max_poll_failures < 1:
            raise ValueError(f"max_poll_failures must be >= 1, got {self.max_poll_failures}")


BUSY_STATES = ("supervised_train", "weakly_supervised_train")


class Dialogue:
    """Sentences → events of the state machine → module commands and the robot's words.

    Args:
        services: the modules (see :class:`Services`).
        detections: returns the latest Detections from the detector, or None if none arrived.
        recent: returns the detector's recent Detections of frames, oldest first (default: the latest alone).
        grammar, spec: default to the shipped ``fsm/grammar.toml`` and ``fsm/manager.toml``.
        clock: wall-clock seconds (compared with detection stamps; ``time.time``).
    """

    #: fires an event of the state machine; added to the model by ``transitions`` (see :func:`build_machine`)
    trigger: Callable[..., bool]

    def __init__(self, services: Services, detections: Callable[[], Detections | None] = lambda: None,
                 config: DialogueConfig = DialogueConfig(), grammar: Grammar | None = None,
                 spec: MachineSpec | None = None, clock: Callable[[], float] = time.time,
                 recent: Callable[[], Sequence[Detections]] | None = None) -> None:
        self.services = services
        self.detections = detections
        self.recent = recent or (lambda: [d] if (d := self.detections()) is not None else [])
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
        self.warnings: deque[str] = deque(maxlen=10)
        self.last_reply: Reply | None = None
        self._reply: Reply | None = None
        self._since = clock()
        self._last_poll = float("-inf")
        self._poll_failures = 0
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
        return self._say(self._reply or Reply(True, "ok"))

    def poll(self) -> None:
        """Periodic work: in a training state, ask the detector whether it is done (see module doc)."""
        if self.state not in BUSY_STATES:
            return
        now = self.clock()
        if now - self._last_poll < self.config.poll_period:
            return
        self._last_poll = now
        if self.state == "supervised_train" and now - self._since > self.config.train_timeout:
            self.warnings.append(f"training {self.training} took over {self.config.train_timeout:g} s")
            self.fire("training_finished", last_trained="")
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
        if isinstance(info.get("classes"), list):
            self.known = [str(c) for c in info["classes"]]
        if info.get("state") == "inference":
            event = "training_finished" if self.state == "supervised_train" else "refinement_finished"
            self.fire(event, last_trained=str(info.get("last_trained") or ""))

    def take_spoken(self) -> list[str]:
        """Everything said since the last call (oldest first)."""
        out = list(self.spoken)
        self.spoken.clear()
        return out

    def status(self) -> dict:
        return {"state": self.state, "training": self.training, "known": self.known,
                "last_reply": None if self.last_reply is None else self.last_reply.line,
                "warnings": list(self.warnings)}

    # ------------------------------------------------------------ helpers
    def phrase(self, key: str, obj: str | None = None, **values: str) -> str:
        return self._fill(self.spec.phrase(key), obj, **values)

    def _fill(self, template: str, obj: str | None, **values: str) -> str:
        words = {"object": humanise(obj or "object"), "training": humanise(self.training or "object"), **values}
        return template.format_map(words)

    def _say(self, reply: Reply) -> Reply:
        self.spoken.append(reply.text)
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

    def _detector_status(self) -> dict:
        line = self.services.call("detector", "status")
        reply = parse_reply(line)
        if not reply.ok or not reply.text:
            raise ValueError(f"status reply {line[:80]!r}")
        info = reply.json()
        if not isinstance(info, dict):
            raise ValueError("status reply is not a JSON object")
        return info

    def _fresh(self) -> Detections | None:
        """The latest detections if recent enough; updates :attr:`known` from any detections."""
        dets = self.detections()
        if dets is None:
            return None
        self.known = list(dets.classes)
        return dets if self.clock() - dets.stamp <= self.config.max_age else None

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
        self._ask("detector", "start refinement")
        try:
            self._ask("explorer", "start")
        except ServiceFailure:
            self._ask("detector", "stop refinement", required=False)  # undo: no exploration, no refinement
            raise
        self._ask("gaze", "stop", required=False)  # the explorer drives the head now
        self._ok("explore")

    def finish_refinement(self, **_) -> None:
        # best effort: the user wants the robot back in Inference even if a module is gone
        self._ask("explorer", "stop", required=False)
        self._ask("detector", "stop refinement", required=False)
        self._ask("gaze", "home", required=False)
        self._ok("stop_refinement")

    def announce_refined(self, **_) -> None:
        self._ask("explorer", "stop", required=False)
        self._ask("gaze", "home", required=False)
        self._ok("refined")

    def announce_detector_lost(self, **_) -> None:
        self.training = None
        self._ask("explorer", "stop", required=False)
        self._ask("gaze", "home", required=False)
        self._reply = Reply(False, self.phrase("detector_lost"))

    def describe_centre(self, **_) -> None:
        dets = self._fresh()
        if dets is None:
            self._reply = Reply(False, self.phrase("see_nothing"))
            return
        width, height = dets.size or (self.config.width, self.config.height)
        since = dets.stamp - self.config.answer_window
        frames = [d for d in self.recent() if since <= d.stamp <= dets.stamp and d.size == dets.size] or [dets]
        label = name_at_centre([(d.boxes, d.scores, d.labels) for d in frames], width, height,
                               self.config.centre_radius)
        if label is None:
            self._ok("dont_know")
        else:
            self._ok("it_is", label)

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

    def say_goodbye(self, **_) -> None:
        self._ask("gaze", "home", required=False)
        self._ok("goodbye")
