"""Text commands tokenised like a YARP Bottle.

``train mug`` → ``["train", "mug"]``; ``set th_low 0.3`` → ``["set", "th_low", 0.3]``;
``say "hello robot"`` → ``["say", "hello robot"]``; ``look (10 20)`` → ``["look", [10, 20]]``.
Integers and floats become numbers, everything else a string; a quoted token is always a string.
YARP's C++ Bottle is not available from Python without the YARP bindings, hence this small parser.
"""
from __future__ import annotations

from typing import TypeAlias

Value: TypeAlias = int | float | str | list["Value"]


class BottleSyntaxError(ValueError):
    """A command line that cannot be tokenised (unbalanced quotes or parentheses)."""


def _atom(text: str) -> Value:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    # "nan"/"inf" stay words: commands never mean them as numbers.
    return value if value == value and abs(value) != float("inf") else text


def parse(line: str) -> list[Value]:
    """Tokenise one command line into a list of values (nested lists for parentheses)."""
    stack: list[list[Value]] = [[]]
    i, n = 0, len(line)
    while i < n:
        c = line[i]
        if c.isspace():
            i += 1
        elif c == '"':
            j, buf = i + 1, []
            while j < n and line[j] != '"':
                if line[j] == "\\" and j + 1 < n:
                    j += 1
                buf.append(line[j])
                j += 1
            if j >= n:
                raise BottleSyntaxError(f"unterminated quoted string in {line!r}")
            stack[-1].append("".join(buf))
            i = j + 1
        elif c == "(":
            stack.append([])
            i += 1
        elif c == ")":
            if len(stack) == 1:
                raise BottleSyntaxError(f"unbalanced ')' in {line!r}")
            inner = stack.pop()
            stack[-1].append(inner)
            i += 1
        else:
            j = i
            while j < n and not line[j].isspace() and line[j] not in '()"':
                j += 1
            stack[-1].append(_atom(line[i:j]))
            i = j
    if len(stack) != 1:
        raise BottleSyntaxError(f"unbalanced '(' in {line!r}")
    return stack[0]


def _fmt(value: Value) -> str:
    if isinstance(value, list):
        return "(" + " ".join(_fmt(v) for v in value) + ")"
    if isinstance(value, str):
        plain = value and not any(ch.isspace() or ch in '()"\\' for ch in value)
        if plain and isinstance(_atom(value), str):
            return value
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def format_bottle(values: list[Value]) -> str:
    """Inverse of :func:`parse`: ``format_bottle(parse(s))`` parses back to the same values."""
    return " ".join(_fmt(v) for v in values)
