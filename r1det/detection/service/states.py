"""The detector's states as data: ``fsm/detector.toml`` read by ``transitions``.

:class:`DetectorSpec` reads the file with the manager's checker (:class:`r1det.manager.machine.MachineSpec`:
states, transitions, refusal texts) and adds what only the detector's states say: the ``state`` each
reports in the status, whether frames are scored and offered for annotation in it, and the replies to
unmet guards. :class:`DetectorStates` is the running machine: :meth:`DetectorStates.fire` moves it, or
returns the refusal text; :meth:`DetectorStates.refusal` only asks. Not thread-safe: the service calls it
under its own lock.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from transitions import Machine

from r1det.manager.machine import MachineSpec
from r1det.resources import load_toml

#: What the manager may read in ``status()["state"]`` (see ``r1det/manager/dialogue.py``).
REPORTED = ("inference", "train", "refine", "retrain")
#: The commands of the detector, as triggers of the file (the worker's events are the other triggers).
COMMANDS = ("train", "forget", "forget_all", "start_refinement", "stop_refinement", "save", "load_model",
            "load_dataset", "list", "cancel")
EVENTS = ("collected", "timed_out", "finished", "recover")


@dataclass(frozen=True)
class DetectorSpec:
    """The checked content of ``fsm/detector.toml``.

    Attributes:
        machine: states, transitions and refusals (the manager's format).
        report: state -> the ``state`` the status reports (one of :data:`REPORTED`).
        scores: states in which each new RGB frame is scored and published.
        offers: states in which scored frames are offered for annotation and annotations are taken.
        unmet: guard name -> reply when the guard is false and no other transition is taken (default:
            the state's refusal).
    """

    machine: MachineSpec
    report: dict[str, str]
    scores: frozenset[str]
    offers: frozenset[str]
    unmet: dict[str, str]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectorSpec:
        machine = MachineSpec.from_dict(data)
        states = data["states"]
        report = {name: str(s.get("report", "")) for name, s in states.items()}
        bad = {n: r for n, r in report.items() if r not in REPORTED}
        if bad:
            raise ValueError(f"detector states: report must be one of {REPORTED}, got {bad}")
        flags = {}
        for key in ("scores", "offers"):
            if any(not isinstance(s.get(key), bool) for s in states.values()):
                raise ValueError(f"detector states: every state needs {key} = true or false")
            flags[key] = frozenset(n for n, s in states.items() if s[key])
        triggers = set(machine.triggers)
        unknown = triggers - set(COMMANDS) - set(EVENTS)
        missing = (set(COMMANDS) | set(EVENTS)) - triggers
        if unknown or missing:
            raise ValueError(f"detector transitions: unknown triggers {sorted(unknown)}, missing {sorted(missing)}")
        unmet = {str(k): str(v) for k, v in dict(data.get("unmet", {})).items()}
        guards = {g for t in machine.transitions for g in t.get("conditions", [])}
        if guards - set(_GUARDS) or set(unmet) - guards:
            raise ValueError(f"detector transitions: guards {sorted(guards)} and [unmet] {sorted(unmet)}; "
                             f"known guards: {_GUARDS}")
        return cls(machine, report, flags["scores"], flags["offers"], unmet)

    @classmethod
    def load(cls, path: str | Path | None = None) -> DetectorSpec:
        """Read ``path`` (default: the shipped ``fsm/detector.toml``)."""
        return cls.from_dict(load_toml(path, "fsm", "detector.toml"))


class _Facts:
    """The model of the machine: its guards read the facts passed with the event (``fire(..., classes=2)``)."""

    state: str

    def has_classes(self, classes: int = 0, **_: Any) -> bool:
        return classes > 0

    def has_annotations(self, annotations: int = 0, **_: Any) -> bool:
        return annotations > 0


_GUARDS = ("has_classes", "has_annotations")


class DetectorStates:
    """The running state machine of one detector.

    Args:
        spec: the states (default: the shipped file).
    """

    def __init__(self, spec: DetectorSpec | None = None, clock: Callable[[], float] = time.time) -> None:
        self.spec = spec or DetectorSpec.load()
        self.clock = clock
        self.since = clock()  # when the reported state last changed (``time.time()``: other processes compare it)
        self._facts = _Facts()
        m = self.spec.machine
        self._machine = Machine(model=self._facts, states=list(m.states), transitions=[dict(t) for t in m.transitions],
                                initial=m.initial, auto_transitions=False, ignore_invalid_triggers=False)

    @property
    def state(self) -> str:
        """The machine's state (a key of the file's ``[states]``)."""
        return self._facts.state

    @property
    def report(self) -> str:
        """The ``state`` the status reports."""
        return self.spec.report[self.state]

    @property
    def scores(self) -> bool:
        return self.state in self.spec.scores

    @property
    def offers(self) -> bool:
        return self.state in self.spec.offers

    def refusal(self, event: str, label: str = "", **facts: Any) -> str | None:
        """None if ``event`` (a command or a worker event) would be taken now with the guards' ``facts``,
        else the refusal text (without "fail "), ``{label}`` filled in. Does not move the machine."""
        if getattr(self._facts, f"may_{event}")(**facts):
            return None
        state = self.state
        unmet = [g for t in self.spec.machine.transitions if t["trigger"] == event and state in t["source"]
                 for g in t.get("conditions", []) if not getattr(self._facts, g)(**facts)]
        text = self.spec.unmet.get(unmet[0], "") if unmet else ""
        return (text or self.spec.machine.refusal(state, event)).format(label=label)

    def fire(self, event: str, label: str = "", **facts: Any) -> str | None:
        """Take ``event`` if :meth:`refusal` allows it (the state may change); returns the refusal or None."""
        text = self.refusal(event, label, **facts)
        if text is None:
            before = self.report
            self._facts.trigger(event, **facts)  # type: ignore[attr-defined]
            if self.report != before:
                self.since = self.clock()
        return text
