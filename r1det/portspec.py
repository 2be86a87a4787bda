"""The port table of a module: what it reads and writes, declared once and used by the runtime (which
opens the ports), the launcher (which checks a manifest's connections before starting anything) and the
docs (``docs/modules.md``'s port tables are rendered from it by ``python -m r1det.tools.portdoc``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from r1det.bus.messages import Message


@dataclass(frozen=True)
class PortSpec:
    """One port of a module.

    Attributes:
        attr: the module attribute the runtime stores the opened port in (``self.<attr>``).
        name: the bus name, e.g. ``/blobExtractor/roi:o`` (usually from a config field).
        direction: ``"in"`` or ``"out"``.
        msg_type: the message class it carries.
        strict: FIFO, nothing dropped (in: a queue of ``queue_size``; out: the publisher blocks) instead of
            latest-only.
        handler: in ports only: the method (``cls.on_depth``) called with each message, under the module
            lock; None: the module reads the port itself (``self.<attr>.read(timeout=0)`` in ``update``).
        queue_size: in, strict: messages kept unread before the oldest is dropped.
        doc: one line for the port table of ``docs/modules.md``.
    """

    attr: str
    name: str
    direction: Literal["in", "out"]
    msg_type: type[Message]
    strict: bool = False
    handler: Callable[[Any, Any], None] | None = None
    queue_size: int = 1024
    doc: str = ""

    def __post_init__(self) -> None:
        if self.direction not in ("in", "out"):
            raise ValueError(f"port {self.name}: direction must be 'in' or 'out', got {self.direction!r}")
        if self.direction == "out" and self.handler is not None:
            raise ValueError(f"port {self.name}: an output port has no handler")

    @property
    def mode(self) -> str:
        return "strict" if self.strict else "latest"


def open_ports(module: Any, specs: tuple[PortSpec, ...]) -> None:
    """Open every port of ``specs`` on ``module.node`` and store it as ``module.<attr>``."""
    for spec in specs:
        if spec.direction == "out":
            port: Any = module.node.out_port(spec.name, spec.msg_type, strict=spec.strict)
        else:
            callback = None if spec.handler is None else spec.handler.__get__(module)
            port = module.node.in_port(spec.name, spec.msg_type, strict=spec.strict, queue_size=spec.queue_size,
                                       callback=callback)
        setattr(module, spec.attr, port)


def markdown_table(specs: tuple[PortSpec, ...]) -> str:
    """The port table of one module, as in ``docs/modules.md``."""
    rows = ["| port | in/out | type | delivery | what |", "|---|---|---|---|---|"]
    for s in specs:
        rows.append(f"| `{s.name}` | {s.direction} | {s.msg_type.TYPE} | {s.mode} | {s.doc} |")
    return "\n".join(rows)
