"""``r1det module manager``: the state machine that orchestrates the application (the paper's rFSM).

In: ``/manager/cmd:i`` (Bottle sentences, spoken or typed; FIFO so none is lost), ``/manager/dets:i``
(Detections from ``/detection/dets:o``, for "what is this" / "where is the X"), ``/manager/blob:i``
(Detections from ``/blobExtractor/roi:o``: the closest blob, the object "what is this" asks about),
``/manager/refine:i`` (Bottles from the tracker and the explorer while exploring: pause, resume, step,
finished, failed; FIFO). Out:
``/manager/speak:o`` (Bottle with one string: everything the robot says, replies and announcements),
``/manager/annotate:o`` (Bottle: the annotation sentences, "let me select one object", "it is a <X>", "add
one object", "delete it", "annotation completed", as commands for the web page's ``/annotator/cmd:i``).
RPC: ``help``, ``status`` (state, the object being learned, warnings) and every sentence of the grammar
(``fsm/grammar.toml``): the whole RPC line is the sentence, the reply is ``ok <what the robot says>`` or
``fail <why>``. The manager commands its peers over RPC (the table ``PEERS`` of
:mod:`r1det.manager.dialogue`: detector, gaze, explorer, selector, tracker; ``--set peers=["gaze=/head/rpc"]``
moves one); a
module that is not running gives a ``fail`` at once, never a hang.
Behaviour: :class:`r1det.manager.dialogue.Dialogue`; states and phrases: ``fsm/manager.toml``.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar

from r1det.bus import Bottle, Detections, RpcError
from r1det.bus.ports import InPort, OutPort
from r1det.config import library_config
from r1det.manager.dialogue import PEERS, Dialogue, DialogueConfig, Reply, ServiceError
from r1det.manager.grammar import Grammar
from r1det.manager.machine import MachineSpec
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec

_BUILTINS = ("help", "status", "quit", "get", "set")


@dataclass(frozen=True)
class ManagerModuleConfig(ModuleConfig, DialogueConfig):
    """The module's ports and RPC peers, and every :class:`DialogueConfig` setting."""

    name: str = "manager"
    period: float = 0.1
    cmd: str = "/manager/cmd:i"
    dets: str = "/manager/dets:i"
    blob: str = "/manager/blob:i"
    refine: str = "/manager/refine:i"
    speak: str = "/manager/speak:o"
    annotate: str = "/manager/annotate:o"
    peers: tuple[str, ...] = ()     # "<peer>=<rpc port>" for a peer not on its default port (see PEERS)
    rpc_timeout: float = 5.0        # seconds to wait for a command's reply
    poll_timeout: float = 2.0       # seconds to wait for the detector's status while training
    grammar: str = ""               # grammar file ("": the shipped fsm/grammar.toml)
    machine: str = ""               # state-machine file ("": the shipped fsm/manager.toml)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rpc_timeout <= 0 or self.poll_timeout <= 0:
            raise ValueError("rpc_timeout and poll_timeout must be positive seconds")
        self.peer_ports()  # checks the names

    def peer_ports(self) -> dict[str, str]:
        """Each peer of :data:`PEERS` → the RPC port it is called on (``peers`` overrides the defaults)."""
        ports = dict(PEERS)
        for item in self.peers:
            peer, sep, port = item.partition("=")
            if not sep or peer.strip() not in PEERS or not port.strip():
                raise ValueError(f"peers: expected '<peer>=<rpc port>' with <peer> one of {', '.join(PEERS)}; "
                                 f"got {item!r}")
            ports[peer.strip()] = port.strip()
        return ports


class BusServices:
    """:class:`r1det.manager.dialogue.Services` over one RPC client per peer; RpcError becomes ServiceError.
    ``status`` (polled while training) waits ``poll_timeout``, every other command ``rpc_timeout``."""

    def __init__(self, node, cfg: ManagerModuleConfig) -> None:
        self.cfg = cfg
        self.clients = {peer: node.rpc_client(port, cfg.rpc_timeout) for peer, port in cfg.peer_ports().items()}

    def call(self, peer: str, command: str) -> str:
        try:
            timeout = self.cfg.poll_timeout if command == "status" else self.cfg.rpc_timeout
            return self.clients[peer].call(command, timeout)
        except RpcError as e:
            raise ServiceError(str(e)) from None


class ManagerModule(Module):
    kind = "manager"
    Config = ManagerModuleConfig
    COMMANDS: ClassVar[dict[str, str]] = {}  # the grammar's sentences are added per instance in all_commands()
    config: ManagerModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    cmd_in: InPort[Bottle]
    dets_in: InPort[Detections]
    blob_in: InPort[Detections]
    refine_in: InPort[Bottle]
    speak_out: OutPort
    annotate_out: OutPort
    SETTINGS = ("centre_radius", "max_age", "poll_period", "max_poll_failures", "train_timeout", "rpc_timeout",
                "poll_timeout", "update_timeout", "blob_gap", "min_blob_overlap", "answer_window")

    @classmethod
    def ports(cls, cfg: ManagerModuleConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("cmd_in", cfg.cmd, "in", Bottle, strict=True, doc="sentences, spoken or typed (none lost)"),
                PortSpec("dets_in", cfg.dets, "in", Detections,
                         doc="the detector's output (connect `/detection/dets:o`), "
                             "for \"what is this\" / \"where is the X\""),
                PortSpec("blob_in", cfg.blob, "in", Detections, handler=cls.on_blob,
                         doc="the closest blob (connect `/blobExtractor/roi:o`): \"what is this\" names the "
                             "detection on it"),
                PortSpec("refine_in", cfg.refine, "in", Bottle, strict=True,
                         doc="while exploring: the tracker's `pause <cause>` / `resume`, the explorer's "
                             "`step i n name` / `finished n` / `failed <why>` (none lost)"),
                PortSpec("speak_out", cfg.speak, "out", Bottle, strict=True,
                         doc="everything the robot says (one string): replies and announcements"),
                PortSpec("annotate_out", cfg.annotate, "out", Bottle, strict=True,
                         doc="annotation by voice: `select`, `label <name>`, `add`, `delete`, `done` "
                             "(connect to `/annotator/cmd:i`)"))

    def configure(self) -> None:
        cfg = self.config
        dcfg = library_config(DialogueConfig, cfg)
        self.grammar = Grammar.load(cfg.grammar or None)
        self.latest: Detections | None = None
        self.latest_at: float | None = None  # time.time() when self.latest arrived
        self.recent: deque[Detections] = deque(maxlen=64)  # detections of frames, for "what is this"
        self.blobs: deque[Detections] = deque(maxlen=64)  # the latest blob boxes, for "what is this"
        self.blobs_dropped = 0
        self.sentences = 0
        self.services = BusServices(self.node, cfg)
        self.dialogue = Dialogue(self.services, self.latest_detections, dcfg, self.grammar,
                                 MachineSpec.load(cfg.machine or None), recent=self.recent_detections,
                                 blobs=lambda: list(self.blobs), received=lambda: self.latest_at,
                                 annotate=lambda words: self.annotate_out.write(Bottle(values=words)))

    def reconfigure(self, old: ManagerModuleConfig, new: ManagerModuleConfig) -> None:
        self.dialogue.config = library_config(DialogueConfig, new)
        self.services.cfg = new  # the timeouts

    def latest_detections(self) -> Detections | None:
        msg = self.dets_in.read(timeout=0)
        if msg is not None:
            self.latest, self.latest_at = msg, time.time()
            if msg.image_seq >= 0:  # not the message announcing a change of classes
                self.recent.append(msg)
        return self.latest

    def on_blob(self, msg: Detections) -> None:
        """Keep a blob box; a message without exactly one box is dropped and counted."""
        if len(msg.labels) != 1:
            self.blobs_dropped += 1
            return
        self.blobs.append(msg)

    def recent_detections(self) -> list[Detections]:
        """The last Detections of frames, oldest first (read in every ``update``)."""
        self.latest_detections()
        return list(self.recent)

    def all_commands(self) -> dict[str, str]:
        base = {k: v for k, v in super().all_commands().items() if k.split()[0] in _BUILTINS}
        return {**base, **{r.form: f"sentence (event {r.event})" for r in self.grammar.rules}}

    def handle_line(self, line: str) -> str:
        """Built-ins as usual; any other line is a sentence (no Bottle parsing: "what's this?" is fine)."""
        words = line.split()
        if words and words[0] in _BUILTINS and (len(words) == 1 or words[0] in ("get", "set")):
            return super().handle_line(line)
        if not words:
            return "fail empty sentence; try help"
        return self.tell(line)

    def tell(self, sentence: str) -> str:
        self.sentences += 1
        reply: Reply = self.dialogue.handle(sentence)
        self.publish_spoken()
        return reply.line

    def publish_spoken(self) -> None:
        for text in self.dialogue.take_spoken():
            self.speak_out.write(Bottle(values=[text]))

    def update(self) -> None:
        while (msg := self.cmd_in.read(timeout=0)) is not None:
            sentence = " ".join(str(v) for v in msg.values)
            if sentence.strip():
                self.tell(sentence)
        self.latest_detections()  # keeps the recent detections for "what is this"
        while (event := self.refine_in.read(timeout=0)) is not None:
            self.dialogue.on_refine(event.values)
            self.publish_spoken()
        self.dialogue.poll()
        self.publish_spoken()

    def status(self) -> dict[str, Any]:
        return {**self.dialogue.status(), "sentences": self.sentences,
                "blobs": {"kept": len(self.blobs), "dropped": self.blobs_dropped},
                "services": {k: c.name for k, c in self.services.clients.items()}}
