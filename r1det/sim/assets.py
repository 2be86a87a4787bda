"""Where the simulator's data files (MJCF, catalog spec) live.

The files ship in the top-level ``sim/`` folder of the repository. An editable install finds them next
to the package; a wheel install puts them under ``<prefix>/share/r1det/sim`` (or a packager may copy
them into ``r1det/_data/sim``). The first folder that holds ``world.xml`` wins.
"""
from __future__ import annotations

import sys
from pathlib import Path

_CANDIDATES = (
    Path(__file__).resolve().parents[2] / "sim",  # repository checkout / editable install
    Path(__file__).resolve().parents[1] / "_data" / "sim",  # data copied into the package
    Path(sys.prefix) / "share" / "r1det" / "sim",  # wheel data-files
)


def asset_dir() -> Path:
    """Return the folder holding ``world.xml``, ``r1.xml`` and ``catalog.toml``.

    Raises:
        FileNotFoundError: if none of the known locations holds the files.
    """
    for path in _CANDIDATES:
        if (path / "world.xml").is_file():
            return path
    tried = ", ".join(str(p) for p in _CANDIDATES)
    raise FileNotFoundError(f"r1det simulator assets (world.xml) not found; looked in: {tried}")
