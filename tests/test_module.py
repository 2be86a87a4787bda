"""The module runtime on a real router: port handlers, ``update`` and RPC commands never overlap (one
lock), a worker runs outside it, ``set``/``get`` are checked against the config's field types, and the
ports of the ``ports()`` table are opened by the runtime."""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, ClassVar

import pytest
import zenoh

from r1det.bus import Bottle, Detections, RpcError, encode, names
from r1det.module import Module, ModuleConfig, run_module
from r1det.portspec import PortSpec
from tests.helpers import wait_until

HOLD_S = 1.0  # how long the held handler waits for a respond() that could only come if they overlapped


@dataclass(frozen=True)
class ProbeConfig(ModuleConfig):
    name: str = "probe"
    period: float = 0.01
    level: int = 1
    ratio: float = 0.5
    verbose: bool = False
    label: str = "x"


class Probe(Module):
    """Records who is inside a handler, ``update`` or ``respond`` whenever one of them starts."""

    kind = "probe"
    Config = ProbeConfig
    COMMANDS = {"probe": "who else is inside (JSON)"}
    SETTINGS = ("level", "ratio", "verbose", "label")
    last: ClassVar[Probe | None] = None

    @classmethod
    def ports(cls, cfg: ProbeConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("ticks_in", "/probe/ticks:i", "in", Bottle, strict=True, handler=cls.on_tick),
                PortSpec("beats_in", "/probe/beats:i", "in", Bottle, handler=cls.on_beat),
                PortSpec("said_out", "/probe/said:o", "out", Bottle))

    def configure(self) -> None:
        self._meter = threading.Lock()  # the probe's instrument only: it guards the records, not the bodies
        self.inside: list[str] = []
        self.overlaps: list[tuple[str, list[str]]] = []
        self.log: list[str] = []
        self.entered = threading.Event()
        self.release = threading.Event()
        self.released_by_respond: bool | None = None
        self.worker_steps_during_hold = 0
        self.step_count = 0
        self.work = self.worker(self._step, name="counter", min_interval=0.005, idle_wait=0.0)
        Probe.last = self

    def _enter(self, who: str) -> None:
        with self._meter:
            if self.inside:
                self.overlaps.append((who, list(self.inside)))
            self.inside.append(who)
            self.log.append(f"{who}+")

    def _exit(self, who: str) -> None:
        with self._meter:
            self.inside.remove(who)
            self.log.append(f"{who}-")

    def _step(self) -> bool:
        self.step_count += 1
        self.work.report({"steps": self.step_count})
        return True

    def on_tick(self, msg: Bottle) -> None:
        self._enter("tick")
        try:
            if msg.values == ["hold"]:
                steps0 = self.step_count
                self.entered.set()
                # respond() sets release: it can only do so while this handler runs if they overlap
                self.released_by_respond = self.release.wait(HOLD_S)
                self.worker_steps_during_hold = self.step_count - steps0
        finally:
            self._exit("tick")

    def on_beat(self, msg: Bottle) -> None:
        self._enter("beat")
        self._exit("beat")

    def update(self) -> None:
        self._enter("update")
        self._exit("update")

    def respond(self, words: list[Any]) -> str | None:
        if words != ["probe"]:
            return None
        self._enter("respond")
        try:
            others = [w for w in self.inside if w != "respond"]
            self.release.set()
            return f"ok {others}"
        finally:
            self._exit("respond")

    def reconfigure(self, old: ProbeConfig, new: ProbeConfig) -> None:
        if new.label == "refused":
            raise ValueError("label 'refused' is refused by the module")


@pytest.fixture
def probe(bus, node):
    """A Probe run by the real runtime (in a thread of this process) on the test's router."""
    Probe.last = None
    code: list[int] = []
    t = threading.Thread(target=lambda: code.append(run_module(Probe, ProbeConfig(), bus, install_signals=False)),
                         daemon=True)
    t.start()
    client = node.rpc_client("/probe/rpc", timeout=10)

    def alive() -> bool:
        try:
            return client.call("help", timeout=1).startswith("ok")
        except RpcError:
            return False
    wait_until(alive, 20, what="probe RPC port")
    yield client, Probe.last
    if t.is_alive():
        assert client.call("quit") == "ok bye"
    t.join(10)
    assert not t.is_alive() and code == [0]


def test_a_port_handler_and_respond_never_run_at_the_same_time(probe, node):
    client, mod = probe
    ticks = node.out_port("/t/ticks:o", Bottle, strict=True)
    beats = node.out_port("/t/beats:o", Bottle)
    mod.ticks_in.connect("/t/ticks:o")
    mod.beats_in.connect("/t/beats:o")
    wait_until(lambda: ticks.has_readers() and beats.has_readers(), 10, what="probe listens")
    ticks.write(Bottle(values=["hold"]))
    assert mod.entered.wait(10), "the tick handler did not run"
    for _ in range(5):
        beats.write(Bottle(values=["beat"]))
    # the handler holds the module: this command may only run once it is done
    assert client.call("probe") == "ok []"
    assert mod.released_by_respond is False, "respond() ran while the port handler was running"
    i = mod.log.index("tick+")
    assert mod.log[i + 1] == "tick-"  # nothing started while the handler ran (no beat, update or respond)
    assert mod.log.index("respond+") > i + 1
    assert mod.worker_steps_during_hold > 0  # the worker runs outside the lock
    assert mod.overlaps == []
    status = client.ask("status")
    assert status["workers"]["counter"]["running"] and status["workers"]["counter"]["progress"]["steps"] > 0
    assert set(status["ports"]) >= {"/probe/ticks:i", "/probe/beats:i", "/probe/said:o"}  # opened from the table


def test_status_accounts_for_every_payload_of_an_input_port(probe, node):
    """received + dropped_bad + overwritten + pending = what arrived, with the port's reader held up."""
    client, mod = probe
    key = names.data_key(node.namespace, "/t/acc:o")
    mod.ticks_in.connect("/t/acc:o")
    pub = node.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    wait_until(lambda: pub.matching_status.matching, 10, what="probe listens")
    pub.put(encode(Bottle(values=["hold"])))  # the handler holds the module until released
    assert mod.entered.wait(10), "the tick handler did not run"
    for payload in (b"garbage", encode(Detections()), encode(Bottle(values=["x"]))):
        pub.put(payload)
    # while the handler holds the module, the three wait unread (port_stats takes no lock; status would wait)
    held = wait_until(lambda: (p := mod.port_stats()["/probe/ticks:i"])["pending"] == 3 and p, 10,
                      what="three payloads pending")
    assert (held["received"], held["dropped_bad"], held["overwritten"]) == (1, 0, 0)
    mod.release.set()

    def counts():
        p = client.ask("status")["ports"]["/probe/ticks:i"]
        return p if p["pending"] == 0 and p["received"] + p["dropped_bad"] == 4 else None
    p = wait_until(counts, 10, what="all four payloads accounted for")
    assert (p["received"], p["dropped_bad"], p["overwritten"]) == (2, 2, 0) and p["connections"] == ["/t/acc:o"]
    pub.undeclare()


@pytest.mark.parametrize("line", ["help me", "status now", "quit 3", "quit now please"])
def test_built_ins_take_no_arguments(probe, line):
    client, _ = probe
    assert client.call(line) == f"fail usage: {line.split()[0]} (no arguments)"
    assert client.call("help").startswith("ok")  # "quit 3" did not stop the module


def test_a_line_that_is_not_utf8_gets_a_fail_reply(probe, node):
    key = names.rpc_key(node.namespace, "/probe/rpc")
    got = [r.ok.payload.to_string() for r in node.session.get(key, payload=b"\xff\xfe status", timeout=10) if r.ok]
    assert len(got) == 1 and got[0].startswith("fail unknown command"), got


def test_set_and_get_check_names_types_and_what_may_change(probe):
    client, mod = probe
    assert client.ask("get") == {"level": 1, "ratio": 0.5, "verbose": False, "label": "x"}
    assert client.call("set level 3") == "ok level = 3" and client.ask("get level") == 3 and mod.config.level == 3
    assert client.call("set ratio 2") == "ok ratio = 2.0"  # an int where a float is expected
    assert client.call("set verbose false") == "ok verbose = false" and mod.config.verbose is False
    assert client.call("set verbose true") == "ok verbose = true" and mod.config.verbose is True
    assert client.call("set label 42") == 'ok label = "42"'  # a string field takes the word as it is
    assert client.call("set level 2.5") == "fail level: expects int, got 2.5"
    assert client.call("set verbose 1") == "fail verbose: expects bool, got 1"
    assert client.call("set colour red").startswith("fail unknown parameter 'colour'; settable: level, ratio")
    assert client.call("set period 1").startswith("fail parameter 'period' cannot change at run time")
    assert client.call("set period 0 x") == "fail usage: set <param> <value>"
    assert client.call("set label refused") == "fail label 'refused' is refused by the module"
    assert mod.config.label == "42"  # a refused change leaves the config as it was
    assert client.ask("get period") == 0.01  # any setting can be read
    assert client.call("get nothing").startswith("fail usage: get [<param>]")
    assert "set <param> <value>" in client.call("help") and "level ratio verbose label" in client.call("help")
