"""What the live viewer shows of the robot: the manager's state, the selector's and the tracker's counts.

:class:`PeerStatus` asks each peer it is given over RPC, ``status`` on the manager and ``stats`` on the
selector and the tracker, and boils each reply down to the few values the page shows
(:func:`robot_summary`, :func:`selector_summary`, :func:`tracker_summary`). The summary is one JSON object
with a key per asked peer (``robot``, ``selector``, ``tracker``; a peer with no port configured is left
out), each ``{"port", "reachable", "error", ...values}``:

* ``robot``: ``state`` (the manager's state name), ``step`` and ``steps`` (the exploration's progress, None
  outside it), ``paused`` (the tracker's pause cause while a human is asked, else None);
* ``selector``: ``seen`` (frames decided), ``asked`` (sent on to be annotated), ``self_labelled``;
* ``tracker``: ``answered`` (asks answered from its tracks), ``to_human`` (asks sent to a human).

A peer that does not answer (no such port on the bus, or no reply within :data:`RPC_TIMEOUT`) is
``reachable: false``; one that answers ``fail <reason>`` or not the JSON expected is reachable with an
``error``. Both are counted (:meth:`PeerStatus.stats`) and logged, never raised. Replies are split by the
bus's one reply parser, :func:`r1det.bus.parse_reply`. The calls go through an injected
``call(port, command) -> reply line`` that raises :class:`~r1det.bus.RpcError` when nobody answers (the
module passes its RPC clients; tests a function), so this needs no bus.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from r1det.bus.rpc import RpcError, RpcFailed, parse_reply

log = logging.getLogger(__name__)

#: seconds one peer may take to answer (three peers at most: a round never takes over 3 s)
RPC_TIMEOUT = 1.0
#: a call to a peer: (RPC port, command line) -> reply line; raises RpcError when nobody answers
Call = Callable[[str, str], str]


@dataclass(frozen=True)
class PeerStatusConfig:
    """Which peers the viewer shows, and how often they are asked.

    Attributes:
        manager_rpc: the manager's RPC port, asked ``status`` (robot state, exploration step) ("": not asked).
        selector_rpc: the selector's RPC port, asked ``stats`` (frames seen, asked, self-labelled) ("": not asked).
        tracker_rpc: the tracker's RPC port, asked ``stats`` (asks answered from its tracks, sent to a
            human) ("": not asked).
        status_period: seconds between two rounds of questions (> 0).
    """

    manager_rpc: str = ""
    selector_rpc: str = ""
    tracker_rpc: str = ""
    status_period: float = 1.0

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)  # cooperative, as ModuleConfig
        if parent is not None:
            parent()
        if not self.status_period > 0:
            raise ValueError(f"status_period must be positive (seconds), got {self.status_period}")

    def peers(self) -> dict[str, tuple[str, str]]:
        """Summary key -> (RPC port, command), for the peers that have a port."""
        asked = {"robot": (self.manager_rpc, "status"), "selector": (self.selector_rpc, "stats"),
                 "tracker": (self.tracker_rpc, "stats")}
        return {key: spec for key, spec in asked.items() if spec[0]}


def _count(value: Any) -> int:
    """A count of a stats reply: an int, or a dict of counts by cause with its ``total``."""
    if isinstance(value, dict):
        value = value.get("total", sum(v for v in value.values() if isinstance(v, int)))
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"a count must be an integer, got {value!r}")
    return value


def robot_summary(status: dict[str, Any]) -> dict[str, Any]:
    """The manager's ``status`` JSON -> ``{"state", "step", "steps", "paused"}`` (see module doc)."""
    state = status["state"]
    if not isinstance(state, str):
        raise ValueError(f"state must be a name, got {state!r}")
    # the manager keeps the last exploration's progress after it ends: shown only while exploring
    exploration = (status.get("exploration") or {}) if state == "weakly_supervised_train" else {}
    return {"state": state, "step": exploration.get("step"), "steps": exploration.get("steps"),
            "paused": status.get("paused")}


def selector_summary(stats: dict[str, Any]) -> dict[str, Any]:
    """The selector's ``stats`` JSON -> ``{"seen", "asked", "self_labelled"}`` (frames)."""
    return {"seen": _count(stats["seen"]), "asked": _count(stats["asked"]),
            "self_labelled": _count(stats["self_labelled"])}


def tracker_summary(stats: dict[str, Any]) -> dict[str, Any]:
    """The tracker's ``stats`` JSON -> ``{"answered", "to_human"}`` (asks)."""
    return {"answered": _count(stats["answered_by_tracker"]), "to_human": _count(stats["sent_to_human"])}


SUMMARIES: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "robot": robot_summary, "selector": selector_summary, "tracker": tracker_summary}


class PeerStatus:
    """Asks the peers of ``config`` (see module doc); :meth:`poll` returns the summary.

    Args:
        config: the peers' RPC ports.
        call: sends a command to a port and returns the reply line; raises RpcError when nobody answers.
    """

    def __init__(self, config: PeerStatusConfig, call: Call) -> None:
        self.config = config
        self.call = call
        self.counts: dict[str, dict[str, Any]] = {key: {"asked": 0, "unreachable": 0, "failed": 0, "last_error": ""}
                       for key in config.peers()}
        self._failing: dict[str, str] = {}  # key -> the error last logged, while the peer keeps failing

    def poll(self) -> dict[str, Any]:
        """One round: every peer asked once, in turn. Returns ``{key: entry}`` (module doc)."""
        return {key: self.ask(key, port, command) for key, (port, command) in self.config.peers().items()}

    def ask(self, key: str, port: str, command: str) -> dict[str, Any]:
        """Peer ``key``'s entry: ``command`` sent to ``port``, the reply summarised."""
        counts = self.counts[key]
        counts["asked"] += 1
        entry: dict[str, Any] = {"port": port, "reachable": True, "error": ""}
        try:
            reply = parse_reply(self.call(port, command))
            entry.update(SUMMARIES[key](reply.json()))
            if self._failing.pop(key, None) is not None:
                log.info("%s (%s) answers again", key, port)
            return entry
        except RpcError as e:
            counts["unreachable"] += 1
            entry.update(reachable=False, error="not reachable")
            why = str(e)
        except (RpcFailed, ValueError, KeyError, TypeError, AttributeError) as e:
            counts["failed"] += 1
            why = f"fail {e}" if isinstance(e, RpcFailed) else f"no {e} in the reply" if isinstance(e, KeyError) \
                else f"a bad reply: {e}"
            entry["error"] = why[:120]
        if self._failing.get(key) != why:  # logged once, not every round
            log.info("%s (%s %s): %s", key, port, command, why)
            self._failing[key] = why
        counts["last_error"] = why
        return entry

    def stats(self) -> dict[str, dict[str, Any]]:
        """Per peer: rounds ``asked``, ``unreachable`` and ``failed`` answers, the ``last_error``."""
        return {key: dict(c) for key, c in self.counts.items()}
