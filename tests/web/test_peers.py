"""The viewer's summary of the robot (no bus): the real manager's, selector's and tracker's status and stats
boiled down, and a peer that does not answer, refuses or answers garbage shown as such and counted."""
from __future__ import annotations

import json

import pytest

from r1det.bus import RpcError
from r1det.manager.dialogue import Dialogue, DialogueConfig
from r1det.refinement.selection import Selector
from r1det.refinement.tracking import AnnotationTracker
from r1det.web.peers import PeerStatus, PeerStatusConfig, robot_summary, selector_summary, tracker_summary
from tests.manager.fakes import RecordingServices

PORTS = PeerStatusConfig(manager_rpc="/manager/rpc", selector_rpc="/WSModule/rpc",
                         tracker_rpc="/AnnotationsPropagator/rpc")


def test_the_real_libraries_replies_are_summarised():
    status = Dialogue(RecordingServices(), lambda: None, DialogueConfig()).status()
    assert robot_summary(status) == {"state": "inference", "step": None, "steps": None, "paused": None}
    exploring = {**status, "state": "weakly_supervised_train", "paused": "no_tracks",
                 "exploration": {"step": 3, "steps": 12, "name": "table"}}
    assert robot_summary(exploring) == {"state": "weakly_supervised_train", "step": 3, "steps": 12,
                                        "paused": "no_tracks"}
    ended = {**exploring, "state": "inference", "paused": None}  # the manager keeps the last progress
    assert robot_summary(ended) == {"state": "inference", "step": None, "steps": None, "paused": None}
    assert selector_summary(Selector().stats()) == {"seen": 0, "asked": 0, "self_labelled": 0}
    assert tracker_summary(AnnotationTracker().stats()) == {"answered": 0, "to_human": 0}


class Peers:
    """``call(port, command)`` answered from a dict of reply lines; a port missing from it is not on the bus."""

    def __init__(self, replies: dict[str, str]) -> None:
        self.replies = replies
        self.calls: list[tuple[str, str]] = []

    def __call__(self, port: str, command: str) -> str:
        self.calls.append((port, command))
        if port not in self.replies:
            raise RpcError(f"no RPC port {port} on the bus")
        return self.replies[port]


def test_each_peer_is_asked_its_command_and_summarised():
    peers = Peers({"/manager/rpc": "ok " + json.dumps({"state": "inference", "exploration": None, "paused": None}),
                   "/WSModule/rpc": "ok " + json.dumps({"seen": 40, "asked": {"no_box": 3, "low_box": 2, "total": 5},
                                                        "self_labelled": 30}),
                   "/AnnotationsPropagator/rpc": "ok " + json.dumps({"answered_by_tracker": 4, "sent_to_human": 1})})
    poller = PeerStatus(PORTS, peers)
    summary = poller.poll()
    assert peers.calls == [("/manager/rpc", "status"), ("/WSModule/rpc", "stats"),
                           ("/AnnotationsPropagator/rpc", "stats")]
    assert summary == {
        "robot": {"port": "/manager/rpc", "reachable": True, "error": "", "state": "inference", "step": None,
                  "steps": None, "paused": None},
        "selector": {"port": "/WSModule/rpc", "reachable": True, "error": "", "seen": 40, "asked": 5,
                     "self_labelled": 30},
        "tracker": {"port": "/AnnotationsPropagator/rpc", "reachable": True, "error": "", "answered": 4,
                    "to_human": 1}}
    assert poller.poll() == summary                                    # nothing changed: the same summary
    assert all(c == {"asked": 2, "unreachable": 0, "failed": 0, "last_error": ""} for c in poller.stats().values())


def test_a_peer_absent_refusing_or_answering_garbage_is_shown_and_counted_never_raised():
    peers = Peers({"/manager/rpc": "fail busy", "/WSModule/rpc": "ok {\"seen\": \"many\"}"})  # no tracker at all
    poller = PeerStatus(PORTS, peers)
    summary = poller.poll()
    assert summary["tracker"] == {"port": "/AnnotationsPropagator/rpc", "reachable": False, "error": "not reachable"}
    assert summary["robot"] == {"port": "/manager/rpc", "reachable": True, "error": "fail busy"}
    assert summary["selector"] == {"port": "/WSModule/rpc", "reachable": True,
                                   "error": "a bad reply: a count must be an integer, got 'many'"}
    peers.replies["/WSModule/rpc"] = "ok " + json.dumps({"seen": 1})
    assert poller.ask("selector", "/WSModule/rpc", "stats")["error"] == "no 'asked' in the reply"
    peers.replies["/WSModule/rpc"] = "ok many frames"
    assert poller.ask("selector", "/WSModule/rpc", "stats")["error"].startswith("a bad reply: reply is not JSON")
    stats = poller.stats()
    assert (stats["tracker"]["unreachable"], stats["robot"]["failed"], stats["selector"]["failed"]) == (1, 1, 3)
    assert "no RPC port /AnnotationsPropagator/rpc" in stats["tracker"]["last_error"]
    peers.replies["/AnnotationsPropagator/rpc"] = "ok " + json.dumps({"answered_by_tracker": 2, "sent_to_human": 0})
    back = poller.poll()["tracker"]                                   # the peer came back
    assert back["reachable"] and (back["answered"], back["to_human"]) == (2, 0)


def test_only_the_peers_with_a_port_are_asked():
    peers = Peers({})
    assert PeerStatus(PeerStatusConfig(), peers).poll() == {} and peers.calls == []
    assert list(PeerStatus(PeerStatusConfig(selector_rpc="/s/rpc"), peers).poll()) == ["selector"]


def test_the_period_must_be_positive():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="status_period"):
            PeerStatusConfig(status_period=bad)


def test_the_annotator_module_refuses_a_bad_period_too():
    from r1det.modules.annotator import AnnotatorModuleConfig

    with pytest.raises(ValueError, match="status_period"):
        AnnotatorModuleConfig(status_period=0)
    assert AnnotatorModuleConfig(tracker_rpc="/t/rpc").tracker_rpc == "/t/rpc"
