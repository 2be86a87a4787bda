"""The fuzzing strategies of ``tests/fuzz.py`` draw what they promise: payloads ``decode`` rejects, valid odd
messages it accepts, lines every module answers with ``fail``, answers the annotator refuses. Checked here
without a bus, so the end-to-end fuzz (tests/e2e/test_fuzzed_application.py) can trust its counts."""
from __future__ import annotations

import json

import pytest

from r1det.bus.messages import REGISTRY, Bottle, decode
from r1det.module import Module
from r1det.modules import MODULES, load_module_class
from r1det.web.queue import AnnotationQueue, QueueConfig, ReplyError
from tests import fuzz


@pytest.mark.parametrize("type_name", sorted(REGISTRY))
def test_invalid_payloads_are_rejected_and_odd_ones_accepted(type_name):
    t = REGISTRY[type_name]
    invalid = fuzz.generate(fuzz.invalid_payloads(t), 200, seed=3)
    odd = fuzz.generate(fuzz.odd_payloads(t), 50, seed=3)
    assert len(invalid) == 200 and not any(fuzz.accepts(b, t) for b in invalid)
    assert len(set(invalid)) > 100  # varied, not one payload repeated (147 to 190 of 200 measured)
    assert all(type(decode(b, t)) is t for b in odd)


def test_generate_is_reproducible():
    s = fuzz.invalid_payloads(Bottle)
    assert fuzz.generate(s, 50, seed=1) == fuzz.generate(s, 50, seed=1)


def test_huge_payloads_exceed_the_limit():
    assert all(len(p) > fuzz.MAX_PAYLOAD for p in fuzz.huge_payloads())


def test_command_arity_reads_the_syntax_strings():
    sim = fuzz.command_arity(load_module_class("sim"))
    assert sim["rate"] == (1, 1) and sim["pause"] == (0, 0) and sim["scene"][1] >= 4 and sim["get"] == (0, 1)


@pytest.mark.parametrize("kind", sorted(MODULES))
def test_rpc_lines_are_all_refused_by_the_runtime(kind):
    """Lines for a module, answered by its runtime's ``handle_line`` where it needs no running module: the
    built-ins and ``set``/``get`` (the module's own commands are checked against the real processes)."""
    cls = load_module_class(kind)
    lines = fuzz.generate(fuzz.rpc_lines(cls), 300, seed=5)
    arity = fuzz.command_arity(cls)
    assert any(line.split()[:1] == ["set"] for line in lines) and any(len(line) > 0 for line in lines)
    mod = cls.__new__(cls)
    mod.config = cls.Config()
    mod.respond = lambda words: None  # what a module answers for words that are not its command
    mod.reconfigure = lambda old, new: None
    for line in lines:
        words = line.split()
        if words and words[0] in ("help", "status", "quit", "get", "set"):
            assert Module.handle_line(mod, line).startswith("fail"), line  # the runtime's (the manager's: sentences)
        elif words and words[0] in arity:
            assert len(words) - 1 not in range(arity[words[0]][0], arity[words[0]][1] + 1) or "(" in line, line


def test_answer_bodies_are_refused_by_the_queue():
    import numpy as np

    from r1det.bus import AnnotationRequest, Image

    q = AnnotationQueue(QueueConfig())
    q.ask(AnnotationRequest(request_id="open", image=Image.rgb(np.zeros((240, 320, 3), np.uint8), seq=1)))
    refused = 0
    for body in fuzz.generate(fuzz.answer_bodies("open"), 300, seed=9):
        try:
            value = json.loads(body)
        except (ValueError, UnicodeDecodeError):
            refused += 1
            continue
        try:
            q.answer(value)
        except ReplyError:
            refused += 1
    assert refused == 300 and q.stats()["answered"] == 0
