"""Atomic, versioned, weights-only-safe files for detector models and datasets.

A file is a dict of tensors, lists, dicts, strings and numbers written by ``torch.save`` to a
temporary file in the destination folder, fsync'ed, then renamed over the destination
(``os.replace`` is atomic on POSIX), so a crash never leaves a half-written model. Loading uses
``torch.load(weights_only=True)``: no arbitrary code runs from a file.
"""

from __future__ import annotations

import os
import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_save", "load_checked"]


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, fsync it, rename it over ``path`` and
    fsync the folder; the folder is created if missing, the file is readable by all (0644). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass  # some filesystems do not support fsync on folders
    return path


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(data))


def atomic_save(payload: dict[str, object], path: str | os.PathLike[str]) -> Path:
    """``torch.save`` payload to path atomically (see :func:`atomic_write`)."""
    import torch  # here, not at the top: the store and the module configs import this file without torch

    return atomic_write(path, lambda fh: torch.save(payload, fh))


def load_checked(path: str | os.PathLike[str], kind: str, version: int) -> dict[str, object]:
    """Load a file written by ``atomic_save`` and check its header.

    Args:
        path: the file.
        kind: expected ``payload["format"]`` (e.g. "r1det-model").
        version: the supported ``payload["version"]``.
    Raises:
        FileNotFoundError if missing; ValueError if corrupted, of another kind or version.
    """
    import torch  # see atomic_save

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {kind} file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, AttributeError, TypeError) as exc:
        raise ValueError(f"{path} is not a readable {kind} file (corrupted or not written by r1det): {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != kind:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"{path} is not a {kind} file (format {found!r})")
    if payload.get("version") != version:
        raise ValueError(f"{path} has {kind} format version {payload.get('version')!r}; "
                         f"this r1det reads version {version}")
    return payload
