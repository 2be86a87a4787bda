"""The manager's state machine, built with ``transitions`` from the data in ``fsm/manager.toml``.

:class:`MachineSpec` reads and checks the file (states, transitions, refusal texts, the robot's
phrases); :func:`build_machine` binds it to a model object whose methods are the guards and actions
named in the file. The machine is ``queued=True`` (an event fired from inside a callback runs after the
current one) and has no automatic ``to_<state>`` triggers: only the file's transitions exist.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from transitions import Machine

from r1det.resources import load_toml

_TRANSITION_KEYS = {"trigger", "source", "dest", "internal", "conditions", "unless", "before", "after"}
_CALLBACK_KEYS = ("conditions", "unless", "before", "after")


@dataclass(frozen=True)
class StateSpec:
    """name; description; refuse: reply to an event with no transition here; refuse_event: per event."""

    name: str
    description: str
    refuse: str
    refuse_event: dict[str, str]


def _names(value: Any, what: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return list(value)
    raise ValueError(f"{what}: expected a name or a list of names, got {value!r}")


@dataclass(frozen=True)
class MachineSpec:
    """The checked content of ``fsm/manager.toml``.

    Attributes:
        initial: name of the initial state.
        states: state name → :class:`StateSpec`, in file order.
        transitions: dicts ready for ``transitions.Machine`` (``internal`` turned into ``dest=None``).
        say: phrase key → text template of what the robot says.
    """

    initial: str
    states: dict[str, StateSpec]
    transitions: tuple[dict[str, Any], ...]
    say: dict[str, str]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MachineSpec:
        raw_states = data.get("states")
        if not isinstance(raw_states, dict) or not raw_states:
            raise ValueError("state machine: expected a [states.<name>] table per state")
        states = {name: StateSpec(name, str(s.get("description", "")), str(s.get("refuse", "I cannot do that now")),
                                  {str(k): str(v) for k, v in dict(s.get("refuse_event", {})).items()})
                  for name, s in raw_states.items()}
        initial = str(data.get("initial", ""))
        if initial not in states:
            raise ValueError(f"state machine: initial state {initial!r} is not one of {list(states)}")
        transitions = tuple(cls._transition(i, t, states) for i, t in enumerate(data.get("transitions", [])))
        if not transitions:
            raise ValueError("state machine: no [[transitions]]")
        say = {str(k): str(v) for k, v in dict(data.get("say", {})).items()}
        return cls(initial, states, transitions, say)

    @staticmethod
    def _transition(i: int, t: dict[str, Any], states: dict[str, StateSpec]) -> dict[str, Any]:
        unknown = set(t) - _TRANSITION_KEYS
        if unknown:
            raise ValueError(f"transition {i}: unknown keys {sorted(unknown)}; allowed: {sorted(_TRANSITION_KEYS)}")
        trigger = t.get("trigger")
        if not isinstance(trigger, str) or not trigger:
            raise ValueError(f"transition {i}: trigger must be a name")
        source = t.get("source")
        sources = list(states) if source == "*" else _names(source, f"transition {i} ({trigger}) source")
        bad = [s for s in sources if s not in states] or ([] if sources else ["<none>"])
        if bad:
            raise ValueError(f"transition {i} ({trigger}): unknown source states {bad}; states: {list(states)}")
        internal = bool(t.get("internal", False))
        dest = t.get("dest")
        if internal == (dest is not None):
            raise ValueError(f"transition {i} ({trigger}): give either dest or internal = true")
        if dest is not None and dest not in states:
            raise ValueError(f"transition {i} ({trigger}): unknown dest state {dest!r}")
        out: dict[str, Any] = {"trigger": trigger, "source": sources, "dest": None if internal else dest}
        for key in _CALLBACK_KEYS:
            names = _names(t.get(key), f"transition {i} ({trigger}) {key}")
            if names:
                out[key] = names
        return out

    @classmethod
    def load(cls, path: str | Path | None = None) -> MachineSpec:
        """Read ``path`` (default: the shipped ``fsm/manager.toml``)."""
        return cls.from_dict(load_toml(path, "fsm", "manager.toml"))

    @property
    def triggers(self) -> list[str]:
        return list(dict.fromkeys(t["trigger"] for t in self.transitions))

    def callbacks(self) -> set[str]:
        """Every guard and action name the file uses."""
        return {name for t in self.transitions for key in _CALLBACK_KEYS for name in t.get(key, [])}

    def refusal(self, state: str, event: str) -> str:
        """Template of the reply to ``event`` when ``state`` has no transition for it."""
        spec = self.states[state]
        return spec.refuse_event.get(event, spec.refuse)

    def phrase(self, key: str) -> str:
        try:
            return self.say[key]
        except KeyError:
            raise ValueError(f"fsm/manager.toml [say] has no phrase {key!r}") from None


def build_machine(model: object, spec: MachineSpec) -> Machine:
    """A ``transitions`` machine on ``model`` from ``spec``; every callback must be a method of ``model``.

    Raises:
        ValueError: a guard or action named in the file is missing on the model, or a trigger would
            hide one of the model's attributes.
    """
    missing = sorted(n for n in spec.callbacks() if not callable(getattr(model, n, None)))
    if missing:
        raise ValueError(f"{type(model).__name__} lacks the callbacks {missing} named in the state machine")
    clash = sorted(t for t in spec.triggers if hasattr(model, t))
    if clash:
        raise ValueError(f"triggers {clash} clash with attributes of {type(model).__name__}")
    return Machine(model=model, states=list(spec.states), transitions=[dict(t) for t in spec.transitions],
                   initial=spec.initial, queued=True, auto_transitions=False, ignore_invalid_triggers=False)
