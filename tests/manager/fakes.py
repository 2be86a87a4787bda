"""A recording stand-in for the modules the manager commands (library tests only; the module test
uses real processes)."""
from __future__ import annotations

import json

from r1det.manager.dialogue import ServiceError


class RecordingServices:
    """Answers ``ok`` to every command and records it; ``absent`` services raise ServiceError,
    ``refuse`` maps a command to the ``fail`` reply it gets, ``replies`` a (service, command) to its whole
    reply line; ``detector_status`` is the detector's status JSON, ``statuses`` the others' (default ``{}``)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []
        self.absent: set[str] = set()
        self.refuse: dict[str, str] = {}
        self.replies: dict[tuple[str, str], str] = {}
        self.detector_status: dict = {"state": "inference", "last_trained": ""}
        self.statuses: dict[str, dict] = {}

    def _answer(self, service: str, command: str) -> str:
        self.calls.append((service, command))
        if service in self.absent:
            raise ServiceError(f"no RPC port for the {service}")
        if command in self.refuse:
            return f"fail {self.refuse[command]}"
        if (service, command) in self.replies:
            return self.replies[(service, command)]
        if command == "status":
            return "ok " + json.dumps(self.detector_status if service == "detector" else self.statuses.get(service, {}))
        return "ok"

    def call(self, peer: str, command: str) -> str:
        return self._answer(peer, command)

    def sent(self, service: str) -> list[str]:
        return [c for s, c in self.calls if s == service and c != "status"]

    def commands(self) -> list[tuple[str, str]]:
        """Every call but the status polls, in order."""
        return [(s, c) for s, c in self.calls if c != "status"]
