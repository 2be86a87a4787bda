"""Where the data folders (``ports/ fsm/ models/ sim/``) are, in a checkout or an installed wheel."""
from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_path(folder: str) -> Path:
    """The folder shipped in the wheel (``r1det/_data/<folder>``) or at the top of a checkout."""
    for candidate in (_PACKAGE / "_data" / folder, _PACKAGE.parent / folder):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"data folder {folder!r} not found (looked in the package and the checkout)")


def load_toml(path: str | Path | None, folder: str, default: str) -> dict:
    """The TOML table in ``path``, or in the shipped ``<folder>/<default>`` when ``path`` is None.
    FileNotFoundError if missing; :class:`~r1det.files.FileError` (a ValueError naming the file) if damaged."""
    from r1det.files import read_toml

    return read_toml(Path(path) if path else data_path(folder) / default, default)
