"""An output port closed while a callback thread of the same node still writes to it (a module shutting down)."""
from __future__ import annotations

import logging
import threading

from r1det.bus import Bottle, Node
from tests.helpers import wait_until


def test_a_write_after_close_is_dropped_and_counted_not_raised(bus, caplog):
    """The blobber's shutdown: its depth callback was handling a frame when the node undeclared its output."""
    caplog.set_level(logging.ERROR, logger="r1det.bus.ports")
    handling, closed = threading.Event(), threading.Event()
    with Node("sender", bus) as sender, Node("relay", bus) as relay:
        src = sender.out_port("/t/src:o", Bottle, strict=True)
        out = relay.out_port("/t/relay:o", Bottle)
        results: list[int] = []

        def forward(msg: Bottle) -> None:
            handling.set()
            closed.wait(10)
            results.append(out.write(Bottle(values=msg.values)))

        inp = relay.in_port("/t/relay:i", Bottle, strict=True, connect=["/t/src:o"], callback=forward)
        wait_until(lambda: src.has_readers(), 10, what="the relay listens")
        src.write(Bottle(values=["frame"]))
        assert handling.wait(10)
        out.close()  # what Node.close does to the output while the callback is still running
        closed.set()
        wait_until(lambda: results, 10, what="the callback's write returns")
        assert out.stats.after_close == 1 and out.stats.received == 0
        assert inp.stats.received == 1
    assert not [r for r in caplog.records if "callback failed" in r.getMessage()]
