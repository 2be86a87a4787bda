"""Where a detector keeps its models and datasets: ``<data dir>/models/<name>.pt`` and
``<data dir>/datasets/<name>.pt``, plus ``last.json`` naming the model to reload after a restart.

Names given by users (``save model <name>``) are validated: letters, digits, ``_ . -``, at most 64
characters, not starting with a dot, so no name can reach outside the data directory. Files are written
by :mod:`r1det.detection.serialization` (temporary file, fsync, rename); ``last.json`` likewise. The
temporary files of a save (``.<name>.pt.<random>.tmp``, left behind by a writer that was killed) are never
listed nor loadable by name (a name cannot start with a dot); :meth:`ModelStore.remove_stale_temporaries`
clears them.
"""

from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path

from r1det.detection.serialization import atomic_write_bytes, remove_stale_temporaries
from r1det.files import FileError, read_text, short

log = logging.getLogger(__name__)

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

    @property
    def last_path(self) -> Path:
        return self.root / "last.json"

    def last(self) -> dict[str, str]:
        """``{"model": name, "dataset": name}`` of the last saved files (keys absent if none; ``{}`` if there
        is no ``last.json``). Raises :class:`~r1det.files.FileError` naming ``last.json`` if it is empty,
        truncated, garbled or not such an object."""
        path = self.last_path
        try:
            text = read_text(path, "last.json")
        except FileNotFoundError:
            return {}
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise FileError(path, f"not a valid last.json: {'empty file' if not text.strip() else short(e)}") from None
        if not isinstance(data, dict) or not all(isinstance(data.get(k, ""), str) for k in KINDS):
            raise FileError(path, 'not a valid last.json: expected {"model": "<name>", "dataset": "<name>"}, '
                                  f"got {short(ValueError(text), 60)}")
        return {k: v for k, v in data.items() if k in KINDS}

    def set_last(self, kind: str, name: str) -> None:
        """Record ``name`` as the last ``kind`` saved or loaded (a damaged ``last.json`` is replaced)."""
        try:
            last = self.last()
        except FileError as e:
            log.warning("%s; writing a new one", e)
            last = {}
        atomic_write_bytes(self.last_path, json.dumps({**last, kind: check_name(name)}).encode())

    def remove_stale_temporaries(self, older_than: float = 600.0) -> list[Path]:
        """Remove the temporary files of saves nobody finished (see
        :func:`~r1det.detection.serialization.remove_stale_temporaries`); returns those removed."""
        removed = []
        for folder in (self.root, *(self.root / f"{kind}s" for kind in KINDS)):
            removed += remove_stale_temporaries(folder, older_than)
        return removed
