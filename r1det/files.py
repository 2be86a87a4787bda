"""Reading the project's own files with errors that name them: :class:`FileError` and :func:`read_toml`.

Every file a user hands to r1det (a model, a dataset, the off-line stage weights, ``last.json``, a
manifest, a module or bus config) is read by a function that raises :class:`FileError` (a ValueError)
whose one-line message starts with the file's path and says what is wrong with it: empty, truncated,
garbled, not text, of another kind. A missing file stays a FileNotFoundError (callers often say more,
e.g. which names exist). ``docs/reliability.md`` lists what a user sees for each file and fault.
"""
from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["FileError", "an", "parse_toml", "read_text", "read_toml", "short"]


class FileError(ValueError):
    """A file that exists but cannot be used: empty, truncated, garbled, unreadable or of another kind.

    Attributes:
        path: the file.
    """

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


def an(what: str) -> str:
    """``what`` with its article: "an r1det-model", "a manifest"."""
    return f"{'an' if what[:1] in tuple('aeiou') or what.startswith('r1det') else 'a'} {what}"


def short(exc: BaseException, limit: int = 160) -> str:
    """The first line of ``exc``'s message, at most ``limit`` characters (library errors can be paragraphs)."""
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_text(path: str | os.PathLike[str], what: str) -> str:
    """The UTF-8 text of ``path``; FileNotFoundError if missing, :class:`FileError` if it is a folder, is
    unreadable or is not UTF-8 text (a binary file, garbled bytes). ``what`` names the file's kind."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {what} file at {path}")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FileError(path, f"cannot read the {what} file: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FileError(path, f"not {an(what)} file: not UTF-8 text (byte 0x{data[e.start]:02x} at offset "
                              f"{e.start}; garbled, or a binary file)") from None


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """The TOML document in ``path`` (see :func:`read_text`); a syntax error is a :class:`FileError`
    giving the line and column (a truncated or garbled file, or JSON/YAML given as TOML)."""
    return parse_toml(read_text(path, what), path, what)


def parse_toml(text: str, path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """``text`` (read from ``path``) as TOML; a syntax error is a :class:`FileError` (see :func:`read_toml`)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise FileError(path, f"not {an(what)} file: TOML syntax error: {short(e)}") from None
