"""A module of one's own, in a few lines: count the labels a detector reports, answer on RPC.

    r1det server &                                   # the bus, if none runs
    python examples/my_module.py --set source=/detection/dets:o
    r1det rpc /counter/rpc count                     # -> ok {"mug": 12, "book": 3}

Subclass :class:`r1det.module.Module` with a frozen config dataclass and a table of ports: the runtime
(``run_module``) opens the bus (``R1DET_CONNECT``... or ``~/.config/r1det/bus.toml``) and the ports of
``ports()``, calls ``configure`` once, the port handlers for each message, ``update`` every ``period`` seconds
and ``respond`` for each RPC line (never two of them at a time: no locks needed), adds ``help``, ``status``,
``get``, ``set`` (for the fields in ``SETTINGS``) and ``quit``, and stops cleanly on Ctrl-C. ``--set key=value``
is checked against the config's field types.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from dataclasses import dataclass
from typing import Any

from r1det.bus import Bottle, Detections
from r1det.config import build_config, parse_overrides
from r1det.module import Module, ModuleConfig, run_module
from r1det.portspec import PortSpec


@dataclass(frozen=True)
class CounterConfig(ModuleConfig):
    name: str = "counter"
    source: str = "/detection/dets:o"  # the output port whose detections are counted


class CounterModule(Module):
    kind = "counter"
    Config = CounterConfig
    COMMANDS = {"count": "detections per label so far (JSON)", "reset": "start again from zero"}

    @classmethod
    def ports(cls, cfg: CounterConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("dets", f"/{cfg.name}/dets:i", "in", Detections, strict=True, handler=cls.on_dets),
                PortSpec("seen", f"/{cfg.name}/seen:o", "out", Bottle))  # the labels of each message

    def configure(self) -> None:
        self.counts: Counter[str] = Counter()
        self.dets.connect(self.config.source)

    def on_dets(self, msg: Detections) -> None:
        self.counts.update(msg.labels)
        if msg.labels:
            self.seen.write(Bottle(values=sorted(set(msg.labels))))

    def respond(self, words: list[Any]) -> str | None:
        if words == ["count"]:
            return "ok " + json.dumps(dict(self.counts))
        if words == ["reset"]:
            self.counts.clear()
            return "ok reset"
        return None  # the runtime answers "fail unknown command ..."

    def status(self) -> dict[str, Any]:
        return {"labels": len(self.counts), "detections": sum(self.counts.values())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="one setting (repeatable)")
    args = p.parse_args(argv)
    return run_module(CounterModule, build_config(CounterConfig, parse_overrides(args.set)))


if __name__ == "__main__":
    sys.exit(main())
