"""``r1det module annotator``: the web annotation page and live viewer (DESIGN §7), for people on tablets or laptops.

In: ``/annotator/ask:i`` (AnnotationRequest, strict: connect ``/AnnotationsPropagator/ask:o``),
``/annotator/view:i`` (Image, latest: the head camera, ``/r1sim/head/rgbImage:o``), ``/annotator/dets:i``
(Detections, latest: ``/detection/dets:o``; their ``classes`` are the labels offered), ``/annotator/speak:i``
(Bottle: what the robot says, ``/manager/speak:o``), ``/annotator/cmd:i`` (Bottle: the spoken annotation
commands ``select``, ``label <name>``, ``add``, ``delete``, ``done``, ``nothing``, ``skip``, acted on by every
open page as if its buttons were pressed; anything else is refused and counted), ``/annotator/withdraw:i``
(Bottle ``withdraw <request_id>``: the tracker no longer wants the answer, from
``/AnnotationsPropagator/withdraw:o``; the pages take the request off). Out: ``/annotator/reply:o``
(Annotation, ``annotator="human:<name>"``, exactly the boxes the person left, in image pixels: connect to
``/AnnotationsPropagator/reply:i``), ``/annotator/cmd:o`` (Bottle ``unanswered <request_id> <sentence>``
when nobody answered a request within ``timeout`` seconds, for the manager to say).

At start-up the module prints ``annotator: open http://127.0.0.1:<port>/?token=<token>``: every page, API
call and websocket needs that token (401 without, 403 with a wrong one). The queue (first answer wins,
timeouts, the checks on answers) is :mod:`r1det.web.queue`; the web server, on a thread of its own,
:mod:`r1det.web.server`. Answers come from the server's threads and are handled under the module's lock,
like a port handler. With ``interrupt_rpc`` set (e.g. ``/AnnotationsPropagator/rpc``), a timed-out request
also makes the module call ``interrupt`` there (from a worker, off the lock) when no other request is open,
so that the tracker resumes the exploration at once rather than after its own ``human_timeout``.
With ``manager_rpc``, ``selector_rpc`` or ``tracker_rpc`` set, a worker asks those peers (off the lock) every
``status_period`` seconds for the robot's state and the selector's and tracker's counts
(:mod:`r1det.web.peers`) and hands the summary to the server, which pushes it to the pages when it changed.
"""
from __future__ import annotations

import contextlib
import json
import logging
from dataclasses import dataclass
from queue import Empty, Queue
from typing import Any

from r1det.bus import Annotation, AnnotationRequest, Bottle, Detections, Image, InPort, OutPort, RpcError
from r1det.config import library_config
from r1det.detection.service.commands import valid_label
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.web.peers import RPC_TIMEOUT, PeerStatus, PeerStatusConfig
from r1det.web.queue import AnnotationQueue, QueueConfig, ReplyError
from r1det.web.server import AnnotatorServer, ServerConfig

log = logging.getLogger(__name__)

#: what a page does on each command (DESIGN §7: the original demo's spoken annotation)
PAGE_COMMANDS = ("select", "label <name>", "add", "delete", "done", "nothing", "skip")


def parse_command(words: list[str]) -> dict[str, str] | None:
    """``["label", "mug"]`` -> ``{"command": "label", "label": "mug"}``; None for anything not in
    :data:`PAGE_COMMANDS` (a label must be a class name: :func:`valid_label`)."""
    if len(words) == 1 and words[0] in ("select", "add", "delete", "done", "nothing", "skip"):
        return {"command": words[0]}
    if len(words) == 2 and words[0] == "label" and valid_label(words[1]):
        return {"command": "label", "label": words[1]}
    return None


@dataclass(frozen=True)
class AnnotatorModuleConfig(ModuleConfig, PeerStatusConfig, QueueConfig, ServerConfig):
    """The module's ports, the viewer's peers (``manager_rpc``, ``selector_rpc``, ``tracker_rpc``,
    ``status_period`` seconds), the queue's settings (``timeout`` seconds, ...) and the server's (``host``,
    ``port``, ``tls_cert``, ``tls_key``, ...).

    Attributes:
        interrupt_rpc: the tracker's RPC port to call ``interrupt`` on when a request times out ("" : none).
    """

    name: str = "annotator"
    period: float = 0.1
    ask: str = "/annotator/ask:i"
    view: str = "/annotator/view:i"
    dets: str = "/annotator/dets:i"
    speak: str = "/annotator/speak:i"
    cmd_in: str = "/annotator/cmd:i"
    withdraw: str = "/annotator/withdraw:i"
    reply: str = "/annotator/reply:o"
    cmd: str = "/annotator/cmd:o"
    interrupt_rpc: str = ""


class AnnotatorModule(Module):
    kind = "annotator"
    Config = AnnotatorModuleConfig
    config: AnnotatorModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    ask_in: InPort[AnnotationRequest]
    view_in: InPort[Image]
    dets_in: InPort[Detections]
    speak_in: InPort[Bottle]
    commands_in: InPort[Bottle]
    withdraw_in: InPort[Bottle]
    reply_out: OutPort
    cmd_out: OutPort
    COMMANDS = {"stats": "requests, answers, timeouts, refusals by reason, pages served, peers asked (JSON)",
                "withdraw <request_id>|all": "take open requests off the pages (the robot no longer needs them)"}
    SETTINGS = ("timeout",)

    @classmethod
    def ports(cls, cfg: AnnotatorModuleConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("ask_in", cfg.ask, "in", AnnotationRequest, strict=True, queue_size=64, handler=cls.on_ask,
                         doc="images to annotate with proposed boxes (connect `/AnnotationsPropagator/ask:o`)"),
                PortSpec("view_in", cfg.view, "in", Image, handler=cls.on_view,
                         doc="the live viewer's camera (connect `/r1sim/head/rgbImage:o`)"),
                PortSpec("dets_in", cfg.dets, "in", Detections, handler=cls.on_dets,
                         doc="detections drawn on the viewer; their `classes` are the labels offered "
                             "(connect `/detection/dets:o`)"),
                PortSpec("speak_in", cfg.speak, "in", Bottle, strict=True, queue_size=64, handler=cls.on_speak,
                         doc="what the robot says, shown on the pages (connect `/manager/speak:o`)"),
                PortSpec("commands_in", cfg.cmd_in, "in", Bottle, strict=True, queue_size=64, handler=cls.on_command,
                         doc="spoken annotation commands for the pages: `select`, `label <name>`, `add`, "
                             "`delete`, `done`, `nothing`, `skip`"),
                PortSpec("withdraw_in", cfg.withdraw, "in", Bottle, strict=True, queue_size=64,
                         handler=cls.on_withdraw, doc="`withdraw <request_id>`: the tracker no longer wants the "
                                                      "answer (connect `/AnnotationsPropagator/withdraw:o`)"),
                PortSpec("reply_out", cfg.reply, "out", Annotation, strict=True,
                         doc="the people's answers, `annotator` `human:<name>`, boxes in image pixels "
                             "(connect to `/AnnotationsPropagator/reply:i`)"),
                PortSpec("cmd_out", cfg.cmd, "out", Bottle, strict=True,
                         doc="`unanswered <request_id> <sentence>` when a request times out (for the manager)"))

    def configure(self) -> None:
        self.queue = AnnotationQueue(library_config(QueueConfig, self.config))
        self.server = AnnotatorServer(library_config(ServerConfig, self.config), self.on_answer)
        self._interrupts: Queue[str] = Queue()
        self.interrupts = {"called": 0, "failed": 0}
        self.commands = {"forwarded": 0, "refused": 0}
        if self.config.interrupt_rpc:
            self._tracker = self.node.rpc_client(self.config.interrupt_rpc, timeout=5.0)
            self.worker(self._interrupt_step, name="interrupt", idle_wait=0)
        self.peers = PeerStatus(library_config(PeerStatusConfig, self.config), self._call_peer)
        self._peer_clients = {port: self.node.rpc_client(port, timeout=RPC_TIMEOUT)
                              for port, _ in self.peers.config.peers().values()}
        if self._peer_clients:
            self.worker(self._status_step, name="status", min_interval=self.config.status_period, idle_wait=0)
        url = self.server.start()
        print(f"annotator: open {url}", flush=True)
        log.info("annotator page at %s (token printed on stdout)", url.split("?")[0])

    def reconfigure(self, old: AnnotatorModuleConfig, new: AnnotatorModuleConfig) -> None:
        self.queue.config = library_config(QueueConfig, new)

    # ---------------------------------------------------------------- bus in (under the lock)
    def on_ask(self, msg: AnnotationRequest) -> None:
        accepted, dropped = self.queue.ask(msg)  # a bad or repeated request is counted, not shown
        for rid in dropped:
            self.server.withdraw(rid, "dropped: too many requests waiting")
        if accepted:
            self.server.add_request(msg)

    def on_view(self, msg: Image) -> None:
        if msg.encoding in ("rgb8", "jpeg"):
            self.server.set_frame(msg)

    def on_dets(self, msg: Detections) -> None:
        self.server.set_detections(msg)

    def on_speak(self, msg: Bottle) -> None:
        self.server.speak(" ".join(str(v) for v in msg.values))

    def on_command(self, msg: Bottle) -> None:
        words = [str(v) for v in msg.values]
        command = parse_command(words)
        if command is None:
            self.commands["refused"] += 1
            log.info("annotation command refused: %r (expected %s)", " ".join(words), ", ".join(PAGE_COMMANDS))
            return
        self.commands["forwarded"] += 1
        self.server.command(command)

    def on_withdraw(self, msg: Bottle) -> None:
        """``withdraw <request_id>`` from the tracker: off the pages (an unknown or answered id: nothing)."""
        words = [str(v) for v in msg.values]
        if len(words) != 2 or words[0] != "withdraw":
            self.commands["refused"] += 1
            log.info("withdraw message refused: %r (expected withdraw <request_id>)", " ".join(words))
            return
        for rid in self.queue.withdraw(words[1]):
            self.server.withdraw(rid, "withdrawn by the robot")

    def update(self) -> None:
        for rid in self.queue.expire():
            seconds = f"{self.config.timeout:g}"
            self.server.withdraw(rid, f"timed out: nobody answered in {seconds} s")
            self.cmd_out.write(Bottle(values=["unanswered", rid,
                                              f"nobody annotated the image in {seconds} seconds"]))
            if self.config.interrupt_rpc and not self.queue.pending:
                self._interrupts.put(rid)

    # ---------------------------------------------------------------- from the pages (server threads)
    def on_answer(self, body: Any) -> tuple[int, dict[str, Any]]:
        """A page's answer: checked, published and withdrawn from the other pages, under the module lock."""
        with self.node.callback_lock or contextlib.nullcontext():
            try:
                ann = self.queue.answer(body)
            except ReplyError as e:
                log.info("answer refused (%s): %s", e.reason, e)
                return e.status, {"error": str(e), "reason": e.reason}
            self.reply_out.write(ann)
            self.server.withdraw(ann.request_id, f"answered by {ann.annotator}")
        log.info("answer to %s by %s: %d boxes", ann.request_id, ann.annotator, len(ann.labels))
        return 200, {"ok": True, "request_id": ann.request_id, "boxes": len(ann.labels)}

    def _interrupt_step(self) -> bool:
        try:
            rid = self._interrupts.get(timeout=0.2)
        except Empty:
            return False
        try:
            reply = self._tracker.call("interrupt")
            self.interrupts["called"] += 1
            log.info("request %s timed out; tracker: %s", rid, reply)
        except RpcError as e:
            self.interrupts["failed"] += 1
            log.warning("request %s timed out; interrupt on %s failed: %s", rid, self.config.interrupt_rpc, e)
        return True

    def _call_peer(self, port: str, command: str) -> str:
        return self._peer_clients[port].call(command)

    def _status_step(self) -> bool:
        """One round of questions to the peers (off the lock: each may take up to RPC_TIMEOUT s)."""
        self.server.set_status(self.peers.poll())
        return True

    # ---------------------------------------------------------------- rpc
    def respond(self, words: list[Any]) -> str | None:
        cmd = str(words[0])
        if cmd == "withdraw":
            if len(words) != 2:
                return "fail usage: withdraw <request_id>|all"
            which = str(words[1])
            gone = self.queue.withdraw(None if which == "all" else which)
            if which != "all" and not gone:
                return f"fail no open request {which}; open: {json.dumps(list(self.queue.pending))}"
            for rid in gone:
                self.server.withdraw(rid, "withdrawn by the robot")
            return "ok withdrew " + json.dumps(gone)
        if cmd != "stats":
            return None
        if len(words) != 1:
            return "fail usage: stats (no arguments)"
        return "ok " + json.dumps(self.status())

    def status(self) -> dict[str, Any]:
        return {"url": self.server.url.split("?")[0], "port": self.server.port, "queue": self.queue.stats(),
                "web": self.server.stats(), "interrupts": self.interrupts, "commands": self.commands,
                "peers": self.peers.stats()}

    def close(self) -> None:
        self.server.stop()
