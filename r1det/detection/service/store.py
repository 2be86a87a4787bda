"""Where a detector keeps its models and datasets: ``<data dir>/models/<name>.pt`` and
``<data dir>/datasets/<name>.pt``, plus ``last.json`` naming the model to reload after a restart.

Names given by users (``save model <name>``) are validated: letters, digits, ``_ . -``, at most 64
characters, not starting with a dot, so no name can reach outside the data directory. Files are written
by :mod:`r1det.detection.serialization` (temporary file, fsync, rename); ``last.json`` likewise.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from r1det.detection.serialization import atomic_write_bytes

_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}$")
KINDS = ("model", "dataset")


def check_name(name: str) -> str:
    """``name`` if it is a valid file name for a model or dataset; otherwise ValueError saying why."""
    if not isinstance(name, str) or not _NAME.match(name) or ".." in name:
        raise ValueError(f"invalid name {name!r}: use 1-64 letters, digits, '_', '-' or '.' "
                         "(not starting with '.', no '..', no '/')")
    return name


class ModelStore:
    """Model and dataset files under ``root`` (created on first write)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def path(self, kind: str, name: str) -> Path:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        path = self.root / f"{kind}s" / f"{check_name(name)}.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def names(self, kind: str) -> list[str]:
        folder = self.root / f"{kind}s"
        return sorted(p.stem for p in folder.glob("*.pt")) if folder.is_dir() else []

    def last(self) -> dict[str, str]:
        """``{"model": name, "dataset": name}`` of the last saved files (keys absent if none)."""
        try:
            data = json.loads((self.root / "last.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}
        return {k: v for k, v in data.items() if k in KINDS and isinstance(v, str)} if isinstance(data, dict) else {}

    def set_last(self, kind: str, name: str) -> None:
        data = {**self.last(), kind: check_name(name)}
        atomic_write_bytes(self.root / "last.json", json.dumps(data).encode())
