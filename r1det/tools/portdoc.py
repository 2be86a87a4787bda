"""The port tables of ``docs/modules.md``, rendered from each module's :meth:`~r1det.module.Module.ports`.

``python -m r1det.tools.portdoc`` rewrites every block between ``<!-- ports: <kind> -->`` and
``<!-- /ports -->`` in docs/modules.md with the table of module ``<kind>`` (default config) and the
settings it declares changeable at run time (``SETTINGS``);
``--check`` only says whether the file is up to date (exit code 1 if not; a test runs it).
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from r1det.modules import load_module_class
from r1det.portspec import markdown_table

DOC = Path(__file__).resolve().parents[2] / "docs" / "modules.md"
_BLOCK = re.compile(r"(<!-- ports: (?P<kind>[a-z_]+) -->\n)(?P<body>.*?)(<!-- /ports -->)", re.DOTALL)


def table(kind: str) -> str:
    """The markdown port table of module ``kind`` with its default config, and its run-time settings."""
    cls = load_module_class(kind)
    settable = ", ".join(f"`{name}`" for name in cls.SETTINGS) or "none"
    return (f"{markdown_table(cls.ports(cls.Config()))}\n\n"
            f"Settings that `set <param> <value>` may change at run time: {settable}.")


def render(text: str) -> str:
    """``text`` with every port block regenerated."""
    return _BLOCK.sub(lambda m: f"{m.group(1)}{table(m.group('kind'))}\n{m.group(4)}", text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m r1det.tools.portdoc", description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 if the file is stale, change nothing")
    p.add_argument("path", nargs="?", type=Path, default=DOC, help=f"the document (default {DOC})")
    args = p.parse_args(argv)
    text = args.path.read_text()
    new = render(text)
    if args.check:
        if new != text:
            print(f"{args.path} is stale: run python -m r1det.tools.portdoc", file=sys.stderr)
            return 1
        return 0
    if new != text:
        args.path.write_text(new)
        print(f"updated {args.path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
