"""The house rule on file size: no file of the package over about 400 lines without a line at its top that
says why (a "Why ..." sentence in the module docstring's first lines)."""
from __future__ import annotations

from pathlib import Path

import r1det

LIMIT = 420          # "about 400"
HEAD_LINES = 8       # where the reason must be


def test_long_files_say_why_they_are_long():
    root = Path(r1det.__file__).parent
    unexplained = []
    for path in sorted(root.rglob("*.py")):
        lines = path.read_text().splitlines()
        if len(lines) > LIMIT and not any(line.startswith("Why ") for line in lines[:HEAD_LINES]):
            unexplained.append(f"{path.relative_to(root.parent)} ({len(lines)} lines)")
    assert not unexplained, "files over about 400 lines without a 'Why ...' line at the top: " + ", ".join(unexplained)
