"""The command grammar: spoken or typed sentences → state-machine events with slots.

The rules are data (``fsm/grammar.toml``; its header explains the matching). A pattern is a sequence of
words and ``{label}`` slots; each pattern becomes one anchored regular expression over the normalised
sentence, where a slot takes one or more words. Labels join their words with ``_`` after dropping
leading articles, so spoken names meet catalog names: "the mug 3" and "mug_3" both give ``mug_3``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from r1det.resources import load_toml

ARTICLES = ("the", "a", "an", "this", "that", "my")
_WORD = r"[a-z0-9_]+"
_SLOT = re.compile(r"\{([a-z_]+)\}")


def normalise(sentence: str) -> str:
    """Lower case, apostrophes dropped, other punctuation → spaces, spaces collapsed.

    ``"What's THIS?!"`` → ``"whats this"``.
    """
    text = sentence.lower().replace("'", "").replace("\u2019", "")
    text = re.sub(r"[^a-z0-9_ ]+", " ", text)
    return " ".join(text.split())


def label_from_words(text: str) -> str:
    """``"the red mug"`` → ``red_mug``; ``"mug 3"`` → ``mug_3``; only articles (``"this"``) → ``""``."""
    words = text.split()
    while words and words[0] in ARTICLES:
        words = words[1:]
    return "_".join(words)


def humanise(label: str) -> str:
    """How the robot says a label: ``red_mug`` → ``red mug``."""
    return label.replace("_", " ")


@dataclass(frozen=True)
class Command:
    """A recognised sentence: the event to fire and its slots (e.g. ``{"label": "mug_3"}``)."""

    event: str
    slots: dict[str, str] = field(default_factory=dict)
    sentence: str = ""


@dataclass(frozen=True)
class Rule:
    """One rule of the grammar file: ``event``, its help ``form`` and the compiled patterns."""

    event: str
    form: str
    patterns: tuple[str, ...]
    regexes: tuple[re.Pattern, ...]


def compile_pattern(pattern: str) -> re.Pattern:
    """``"forget {label}"`` → an anchored regex with a named group per slot (one or more words)."""
    parts, seen = [], set()
    for token in pattern.split():
        slot = _SLOT.fullmatch(token)
        if slot:
            name = slot.group(1)
            if name in seen:
                raise ValueError(f"pattern {pattern!r} uses slot {{{name}}} twice")
            seen.add(name)
            parts.append(rf"(?P<{name}>{_WORD}(?: {_WORD})*?)")
        elif "{" in token or "}" in token:
            raise ValueError(f"pattern {pattern!r}: a slot is a whole word like {{label}}, got {token!r}")
        else:
            parts.extend(re.escape(w) for w in normalise(token).split())
    if not parts:
        raise ValueError(f"empty grammar pattern {pattern!r}")
    return re.compile("^" + " ".join(parts) + "$")


class Grammar:
    """Sentences → :class:`Command`; rules tried in order, the first match wins."""

    def __init__(self, rules: list[Rule]) -> None:
        if not rules:
            raise ValueError("a grammar needs at least one rule")
        self.rules = rules

    @classmethod
    def from_dict(cls, data: dict) -> Grammar:
        raw = data.get("rule")
        if not isinstance(raw, list) or not raw:
            raise ValueError("grammar: expected a non-empty [[rule]] array")
        rules = []
        for i, r in enumerate(raw):
            try:
                event, patterns = str(r["event"]), [str(p) for p in r["patterns"]]
            except (KeyError, TypeError):
                raise ValueError(f"grammar rule {i}: expected keys event and patterns (a list)") from None
            if not patterns:
                raise ValueError(f"grammar rule {i} ({event}): no patterns")
            rules.append(Rule(event, str(r.get("form", patterns[0])), tuple(patterns),
                              tuple(compile_pattern(p) for p in patterns)))
        return cls(rules)

    @classmethod
    def load(cls, path: str | Path | None = None) -> Grammar:
        """Read ``path`` (default: the shipped ``fsm/grammar.toml``)."""
        return cls.from_dict(load_toml(path, "fsm", "grammar.toml"))

    @property
    def events(self) -> list[str]:
        return list(dict.fromkeys(r.event for r in self.rules))

    def forms(self) -> list[str]:
        """One example sentence per rule, as shown to the user."""
        return [r.form for r in self.rules]

    def parse(self, sentence: str) -> Command | None:
        """The command ``sentence`` means, or None if no rule matches."""
        text = normalise(sentence)
        for rule in self.rules:
            for rx in rule.regexes:
                m = rx.match(text)
                if m:
                    slots = {k: label_from_words(v) for k, v in m.groupdict().items()}
                    if all(slots.values()):  # "have a look at this" names no object
                        return Command(rule.event, slots, sentence)
        return None

    def not_understood(self, sentence: str) -> str:
        """The reply to a sentence no rule matches: what it was, and every sentence understood."""
        return f"I did not understand '{sentence.strip()}'. I understand: " + "; ".join(self.forms())
