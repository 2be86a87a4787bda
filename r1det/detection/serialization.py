"""Atomic, versioned, weights-only-safe files for detector models and datasets.

A file is a dict of tensors, lists, dicts, strings and numbers written by ``torch.save`` to a
temporary file in the destination folder (``.<name>.<random>.tmp``), fsync'ed, then renamed over the
destination (``os.replace`` is atomic on POSIX), so a crash or a kill in the middle of a save leaves the
previous version in place, and a full disk is an OSError naming the file (``No space left on device``)
with the previous version kept and the temporary file removed. A writer killed with SIGKILL cannot remove
its temporary file: :func:`is_temporary` tells them apart and :func:`remove_stale_temporaries` clears
those nobody writes any more.

Loading (:func:`read_torch`) refuses, with a :class:`~r1det.files.FileError` naming the file, an empty
file, anything that is not a torch zip archive (JSON, text, a legacy pickle), an archive whose central
directory is missing (truncated) or whose CRC-32 checksums disagree (garbled bytes, which ``torch.load``
alone does not notice), and then uses ``torch.load(weights_only=True)``: no arbitrary code runs from a file.
"""

from __future__ import annotations

import errno
import os
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from r1det.files import FileError, an, short

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_save", "is_temporary", "load_checked", "read_torch",
           "remove_stale_temporaries"]

_TMP_SUFFIX = ".tmp"


class _Recorded:
    """The temporary file as the write callback sees it: remembers the first OSError of a write, which
    ``torch.save``'s C++ writer turns into a RuntimeError that no longer says "No space left on device"."""

    def __init__(self, fh: BinaryIO) -> None:
        self._fh = fh
        self.error: OSError | None = None

    def write(self, data: Any) -> int:
        try:
            return self._fh.write(data)
        except OSError as e:
            self.error = self.error or e
            raise

    def flush(self) -> None:
        self._fh.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fh, name)


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, fsync it, rename it over ``path`` and
    fsync the folder; the folder is created if missing, the file is readable by all (0644). Returns the path.

    Raises:
        OSError (of the errno's subclass) naming ``path`` if writing fails (e.g. ``[Errno 28] No space left
        on device: '<path>'``); ``path`` is then untouched and the temporary file removed. Errors of
        ``write`` that are not OSErrors propagate unchanged.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as raw:
            fh = _Recorded(raw)
            try:
                write(fh)  # type: ignore[arg-type]
            except Exception:
                if fh.error is not None:
                    raise fh.error from None
                raise
            raw.flush()
            os.fsync(raw.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(e.errno or errno.EIO, e.strerror or str(e), str(path)) from None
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


def is_temporary(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is the temporary file of an :func:`atomic_write` (finished, interrupted or killed)."""
    name = Path(path).name
    return name.startswith(".") and name.endswith(_TMP_SUFFIX)


def remove_stale_temporaries(folder: str | os.PathLike[str], older_than: float = 600.0) -> list[Path]:
    """Remove the temporary files in ``folder`` not written to for ``older_than`` seconds (those of writers
    that were killed: a live writer keeps its file's time fresh); returns those removed."""
    folder, removed = Path(folder), list[Path]()
    if not folder.is_dir():
        return removed
    now = time.time()
    for p in folder.iterdir():
        try:
            if is_temporary(p) and p.is_file() and now - p.stat().st_mtime > older_than:
                p.unlink()
                removed.append(p)
        except OSError:
            pass  # gone meanwhile, or not ours to remove
    return removed


def read_torch(path: str | os.PathLike[str], what: str) -> object:
    """The object in a ``torch.save`` file, loaded with ``weights_only=True`` after the archive's checks
    (see the module docstring). ``what`` names the file's kind in the messages.

    Raises:
        FileNotFoundError if missing; :class:`~r1det.files.FileError` if empty, truncated, garbled, of
        another kind or unreadable.
    """
    import torch  # see atomic_save

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {what} file at {path}")
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise FileError(path, f"is a folder, not {an(what)} file")
        if size == 0:
            raise FileError(path, f"empty file (0 bytes), not {an(what)} file")
        with open(path, "rb") as f:
            head = f.read(4)
        if not head.startswith(b"PK"):
            raise FileError(path, f"not {an(what)} file: not a torch archive (starts with {head!r}); "
                                  "a file of another kind, or garbled")
        try:
            with zipfile.ZipFile(path) as archive:
                damaged = archive.testzip()  # reads every member and checks its CRC-32
        except (zipfile.BadZipFile, EOFError, ValueError, NotImplementedError) as e:
            raise FileError(path, f"damaged {what} file ({size} bytes): truncated or garbled archive "
                                  f"({short(e)})") from None
        if damaged is not None:
            raise FileError(path, f"damaged {what} file: checksum error in {damaged} (garbled bytes)")
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileError:
        raise
    except OSError as e:
        raise FileError(path, f"cannot read the {what} file: {e.strerror or short(e)}") from None
    except Exception as e:  # torch.load on a damaged archive raises anything (RuntimeError, KeyError, ...)
        raise FileError(path, f"not a readable {what} file ({type(e).__name__}: {short(e)})") from None


def load_checked(path: str | os.PathLike[str], kind: str, version: int) -> dict[str, object]:
    """Load a file written by ``atomic_save`` and check its header.

    Args:
        path: the file.
        kind: expected ``payload["format"]`` (e.g. "r1det-model").
        version: the supported ``payload["version"]``.
    Raises:
        FileNotFoundError if missing; :class:`~r1det.files.FileError` (a ValueError) naming the file if it is
        damaged, of another kind or version.
    """
    path = Path(path)
    payload = read_torch(path, kind)
    if not isinstance(payload, dict) or payload.get("format") != kind:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise FileError(path, f"not {an(kind)} file (format {found!r})")
    if payload.get("version") != version:
        raise FileError(path, f"{kind} format version {payload.get('version')!r}; this r1det reads version {version}")
    return payload
