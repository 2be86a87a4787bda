"""Fuzzed ports, the whole application running (issue 14): the demo application (sim, blobber, gaze, detector,
manager, explorer, selector, tracker, teacher) and the web annotator, as real processes, learn one object and
name it; then every input port of every module gets generated payloads (``tests/fuzz.py``) and every RPC port
generated command lines; no process dies, every payload is accounted for in its module's ``status``, every line
gets a ``fail ...`` reply, and the object is still named.

Per input port (from the modules' ``ports()`` tables): its real connections are taken off and it is connected to
a fuzz source of its own, then it gets

* ``N_INVALID`` payloads ``decode`` rejects (garbage, other types, wrong shapes and dtypes, NaN and inverted
  boxes, wrong-length lists, bad envelopes) and the ``huge_payloads`` (two over the 64 MB limit: a handful per
  port, not 1000, since they are big; published once on a key every port listens to), which must all be
  counted as drops: ``dropped_bad`` (validated and refused), ``overwritten`` (a latest-only port or a full
  strict queue skipped it unread) or still ``pending``; nothing ``received`` (but a real message that waited
  unread when the phase began);
* ``N_ODD`` valid but unusual messages (boxes outside the image, unknown request ids, tiny images, JPEGs that
  are no JPEG, extreme joint targets, Bottles of the wrong arity) that the module's handlers must survive:
  none ``dropped_bad`` (but an invalid payload that waited unread when the phase began), all received,
  overwritten or pending.

Each port's payloads go at ``PACE_RATE`` a second, so that its reader decodes them rather than skip them; a
port its module reads only in another mode (``READ_IN_MODE``) gets them once more with the module in that mode.
Then its real connections come back. Per RPC port: ``N_LINES`` generated lines, the ``long_lines`` and the
``NON_UTF8`` payloads, each answered ``fail ...`` (never silence, never ``fail internal error``). The annotator's
``POST /api/answer`` gets ``N_ANSWERS`` malformed answers, each refused with a 4xx and counted in its ``status``.
The table (per port: tried, counted, crashes) is written to ``fuzz_table.md`` / ``.json`` in the test's folder
and printed; docs/reliability.md shows a measured one.
"""
from __future__ import annotations

import json
import math
import re
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
import zenoh

from r1det.boxes import centre
from r1det.bus import AnnotationRequest, Detections, Image, Joints, encode, names
from r1det.bus.registry import admin
from r1det.demo import _VIEWER
from r1det.launcher import ModuleSpec, load_manifest, module_ports
from r1det.modules import load_module_class
from tests import fuzz
from tests.e2e.demo_app import FLOW_BUDGET, LEARN_BUDGET, hang_guard, launch_demo, status
from tests.helpers import wait_until

N_INVALID = 1000
N_ODD = 150
N_LINES = 1000
N_ANSWERS = 1000
TRAIN_FRAMES = 60
OPEN_ID = "fuzz-open"  # the one request left open on the annotator, so answers reach the box checks
COUNTERS = ("received", "dropped_bad", "overwritten", "pending")
#: input ports their module reads only in another mode than the test's (the gaze reads its detections only in
#: ``look``): port -> (RPC port, the command into that mode, the command back); fuzzed again in that mode
READ_IN_MODE = {"/gaze/dets:i": ("/gaze/rpc", "look {obj}", "track-blob")}
PACE_RATE = 25.0  # payloads a second to each port: about what a module reading once per update (20-30 Hz) reads


def manifest():
    """The demo with the web annotator added beside the teacher (the viewer's ports wired as in ``--annotate``)."""
    demo = load_manifest("demo")
    annotator = ModuleSpec("annotator", "annotator", {"timeout": 600.0})
    return replace(demo, modules=(*demo.modules, annotator), connections=(*demo.connections, *_VIEWER))


@pytest.fixture
def app(bus, tmp_path, monkeypatch):
    yield from launch_demo(bus, tmp_path, monkeypatch, manifest=manifest(),
                           detection={"train_frames": TRAIN_FRAMES, "max_rate": 8.0, "train_timeout": LEARN_BUDGET},
                           manager={"poll_period": 0.2, "train_timeout": LEARN_BUDGET})


def replies_naming(node, obj: str, blobs) -> list[str]:
    """"what is this" 8 times, 1 s apart, with ``obj`` shown as it was taught and the head following it."""
    sim, manager = node.rpc_client("/sim/rpc", timeout=30), node.rpc_client("/manager/rpc", timeout=30)
    assert sim.call(f"scene handheld {obj} mixed 0").startswith("ok")
    assert node.rpc_client("/gaze/rpc", timeout=30).call("track-blob") == "ok tracking the blob"

    def centred():
        m = blobs.read(timeout=0.5)
        return m is not None and len(m.boxes) == 1 and math.dist(centre(m.boxes[0]), (159.5, 119.5)) < 30
    wait_until(centred, 30, 0, what="the gaze centring the blob")
    time.sleep(1.0)  # detections of frames with the object centred (the answer votes over the last second)
    replies = []
    for _ in range(8):
        replies.append(manager.call("what is this"))
        time.sleep(1.0)
    return replies


def port_counts(node, app) -> dict[str, dict[str, int]]:
    """Every input port's counters, from its module's ``status``."""
    out = {}
    for child in app.children:
        st = status(node.rpc_client(child.spec.rpc_port, timeout=30))
        for name, p in st["ports"].items():
            if p["kind"] == "in":
                out[name] = {k: p[k] for k in COUNTERS}
    return out


def settled(node, app, expect: dict[str, int], base: dict[str, dict[str, int]]):
    """The counters once every port has accounted for the ``expect[port]`` payloads sent since ``base``."""
    deadline = time.monotonic() + 120
    while True:
        now = port_counts(node, app)
        delta = {p: {k: now[p][k] - base[p][k] for k in COUNTERS} for p in expect}
        short = {p: (expect[p], d) for p, d in delta.items() if sum(d.values()) < expect[p]}
        if not short:
            return now
        if time.monotonic() > deadline:
            raise AssertionError(f"after 120 s these ports had not accounted for every payload sent "
                                 f"(sent, counters since): {short}")
        time.sleep(0.5)


def stable(node, app):
    """The counters once they stop changing (queued real messages read) for 1 s."""
    last = [port_counts(node, app)]

    def same():
        time.sleep(0.5)
        now = port_counts(node, app)
        ok = all(sum(now[p].values()) == sum(last[0][p].values()) for p in now)
        last[0] = now
        return now if ok else None
    return wait_until(same, 60, 0.5, what="port counters settling once the real connections are off")


def send_paced(inputs, pubs, payloads: dict) -> float:
    """Payload ``k`` of ``payloads[msg_type]`` to every input port at ``k / PACE_RATE`` s (all ports at once);
    returns the seconds taken. Paced so that the readers decode (and the handlers meet) the payloads: sent
    at full speed, a latest-only port skips nearly all of them unread, a newer one overwriting each (counted
    ``overwritten``, as a camera's skipped frames); a reader slower than the pace still skips some."""
    n = len(next(iter(payloads.values())))
    t0 = time.monotonic()
    for k in range(n):
        time.sleep(max(0.0, t0 + k / PACE_RATE - time.monotonic()))
        for _, p in inputs:
            pubs[p.name].put(payloads[p.msg_type][k])
    return time.monotonic() - t0


def fuzz_rpc(node, rpc: str, lines: list[str]) -> dict:
    """Every line to ``rpc``, then the non-UTF-8 payloads; the replies that are not a plain ``fail``."""
    client = node.rpc_client(rpc, timeout=30)
    bad = []
    for line in lines:
        reply = client.call(line)
        if not reply.startswith("fail") or reply.startswith("fail internal error"):
            bad.append((line[:80], reply[:200]))
    key = names.rpc_key(node.namespace, rpc)
    for payload in fuzz.NON_UTF8:
        got = [r.ok.payload.to_string() for r in node.session.get(key, payload=payload, timeout=10) if r.ok]
        if not got or not got[0].startswith("fail") or got[0].startswith("fail internal error"):
            bad.append((repr(payload), repr(got)))
    return {"tried": len(lines) + len(fuzz.NON_UTF8), "bad": bad}


def fuzz_answers(url: str, bodies: list[bytes]) -> dict:
    """Malformed answers to the annotator's ``POST /api/answer``: each must be refused with a 4xx."""
    base, token = re.match(r"(http://[^/]+)/\?token=(\S+)", url).groups()
    statuses = []
    for body in bodies:
        req = urllib.request.Request(f"{base}/api/answer", data=body, method="POST",
                                     headers={"X-Token": token, "Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                statuses.append(r.status)
        except urllib.error.HTTPError as e:
            statuses.append(e.code)
    return {"tried": len(bodies), "statuses": statuses}


@hang_guard(objects=1, waits=2 * 60 + 5 * 120 + 2 * 60 + 2 * 30 + 2 * (N_INVALID + N_ODD) / PACE_RATE + 4 * 120)
def test_every_port_of_the_running_application_survives_fuzzing(app, node, tmp_path):
    sim = node.rpc_client("/sim/rpc", timeout=30)
    manager = node.rpc_client("/manager/rpc", timeout=30)
    obj = next(line.split()[0] for line in sim.call("objects").splitlines()[1:] if line.split()[2:] == ["test", "0"])
    spoken = obj.replace("_", " ")
    blobs = node.in_port("/t/roi:i", Detections, connect=["/blobExtractor/roi:o"])
    state = node.in_port("/t/joints:i", Joints, connect=["/r1sim/joints:o"])

    # teach one object; the payloads are drawn while it learns
    assert sim.call(f"scene handheld {obj} mixed 0").startswith("ok")
    time.sleep(0.5)  # the gaze finds the blob
    assert manager.call(f"have a look at this {spoken}") == f"ok Let me have a look at the {spoken}"
    specs = {c.spec.name: c.spec for c in app.children}
    inputs = [(spec, p) for spec in specs.values() for p in module_ports(spec) if p.direction == "in"]
    types = {p.msg_type for _, p in inputs}
    invalid = {t: fuzz.generate(fuzz.invalid_payloads(t), N_INVALID, 1) for t in types}
    odd = {t: fuzz.generate(fuzz.odd_payloads(t), N_ODD, 2) for t in types}
    # drawn here, not in the sending threads: hypothesis is not thread-safe
    lines = {s.rpc_port: fuzz.generate(fuzz.rpc_lines(load_module_class(s.kind)), N_LINES, 10 + i) + fuzz.long_lines()
             for i, s in enumerate(specs.values())}
    bodies = fuzz.generate(fuzz.answer_bodies(OPEN_ID), N_ANSWERS, 7) + [b"{" * 70_000]  # the last one: too big
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {obj}")
    assert status(manager)["last_reply"] == f"ok Excellent, now I know the {spoken}"
    before_replies = replies_naming(node, obj, blobs)
    assert f"ok It is the {spoken}" in before_replies, before_replies
    pose = wait_until(lambda: state.read(timeout=0.5), FLOW_BUDGET, what="the robot's joints").as_dict()

    # every input port: off its real sources, onto a fuzz source of its own (and the shared key of the huge ones)
    real = {p.name: admin(node, p.name, "info")["connections"] for _, p in inputs}
    pubs = {}
    for i, (_, p) in enumerate(inputs):
        for src in real[p.name]:
            assert admin(node, p.name, f"disconnect {src}")["ok"]
        for src in ("/fuzz/huge:o", f"/fuzz/p{i}:o"):
            assert admin(node, p.name, f"connect {src}")["ok"], p.name
        pubs[p.name] = node.session.declare_publisher(names.data_key(node.namespace, f"/fuzz/p{i}:o"),
                                                      congestion_control=zenoh.CongestionControl.BLOCK)
    wait_until(lambda: all(pub.matching_status.matching for pub in pubs.values()), 30,
               what="every fuzzed port subscribed to its fuzz source")
    base = stable(node, app)

    # phase 1: invalid payloads, then the huge ones: all dropped and counted, none received
    t0 = time.monotonic()
    send_paced(inputs, pubs, invalid)
    counted = settled(node, app, {p.name: N_INVALID for _, p in inputs}, base)
    # the huge payloads (64 MiB each, to every module's session) one at a time, each once every port has
    # counted the one before: sent back to back with both cores busy, one of the two once reached no port
    # (all 29 short by exactly one), most likely lost with the link that a blocked 64 MiB put closes
    huge = fuzz.huge_payloads()
    for payload in huge:
        node.session.put(names.data_key(node.namespace, "/fuzz/huge:o"), payload,
                         congestion_control=zenoh.CongestionControl.BLOCK)
        counted = settled(node, app, {p.name: 1 for _, p in inputs}, counted)
    n_huge = len(huge)
    del huge, payload  # 128 MiB, not kept for the rest of the test
    after_invalid = counted
    t_invalid = time.monotonic() - t0

    # phase 2: valid but odd messages: none dropped as bad
    t0 = time.monotonic()
    send_paced(inputs, pubs, odd)
    after_odd = settled(node, app, {p.name: N_ODD for _, p in inputs}, after_invalid)
    t_odd = time.monotonic() - t0
    # phase 3: the ports a module reads only in another mode, again in that mode
    modal = []
    for port, (rpc, mode, back) in READ_IN_MODE.items():
        spec, p = next((s_, p_) for s_, p_ in inputs if p_.name == port)
        client = node.rpc_client(rpc, timeout=30)
        assert client.call(mode.format(obj=obj)).startswith("ok")
        a = stable(node, app)
        send_paced([(spec, p)], pubs, invalid)
        b = settled(node, app, {port: N_INVALID}, a)
        send_paced([(spec, p)], pubs, odd)
        c = settled(node, app, {port: N_ODD}, b)
        assert client.call(back).startswith("ok")
        modal.append((spec, p, mode.split()[0], a, b, c))
    # one request left open on the annotator (a 320x240 frame), so that malformed answers reach the box checks
    pubs["/annotator/ask:i"].put(encode(AnnotationRequest(request_id=OPEN_ID, image=Image.rgb(
        np.zeros((240, 320, 3), np.uint8), seq=1, stamp=1.0))))

    # the torso back where it was (odd joint targets moved it), then the real connections back
    pubs["/r1sim/torso/cmd:i"].put(encode(Joints(names=[n for n in pose if n.startswith("torso_")],
                                                 positions=[v for n, v in pose.items() if n.startswith("torso_")])))
    for i, (_, p) in enumerate(inputs):
        for src in ("/fuzz/huge:o", f"/fuzz/p{i}:o"):
            assert admin(node, p.name, f"disconnect {src}")["ok"]
        for src in real[p.name]:
            assert admin(node, p.name, f"connect {src}")["ok"]
    for pub in pubs.values():
        pub.undeclare()

    # every RPC port, in parallel (each server answers one line at a time), and the annotator's answers
    t0 = time.monotonic()
    with ThreadPoolExecutor(len(specs) + 1) as pool:
        rpc_jobs = {port: pool.submit(fuzz_rpc, node, port, port_lines) for port, port_lines in lines.items()}
        url = re.search(r"annotator: open (\S+)", (tmp_path / "modules.log").read_text()).group(1)
        annotator = node.rpc_client("/annotator/rpc", timeout=30)
        web_before = status(annotator)
        answers = pool.submit(fuzz_answers, url, bodies).result()
        rpc = {k: f.result() for k, f in rpc_jobs.items()}
    t_rpc = time.monotonic() - t0
    web_after = status(annotator)

    # the table
    rows = []
    phases = [(spec, p, spec.name, base, after_invalid, after_odd, N_INVALID + n_huge)
              for spec, p in inputs]
    phases += [(spec, p, f"{spec.name} ({mode} mode)", a, b, c, N_INVALID) for spec, p, mode, a, b, c in modal]
    for spec, p, module, before_all, after_inv, after_od, n_invalid in phases:
        a, b, c = before_all[p.name], after_inv[p.name], after_od[p.name]
        inv = {k: b[k] - a[k] for k in COUNTERS}
        od = {k: c[k] - b[k] for k in COUNTERS}
        rows.append({"module": module, "process": spec.name, "port": p.name, "type": p.msg_type.TYPE,
                     "delivery": p.mode, "invalid_sent": n_invalid, "dropped_bad": inv["dropped_bad"],
                     "overwritten": inv["overwritten"], "pending": inv["pending"], "received_invalid": inv["received"],
                     "odd_sent": N_ODD, "odd_received": od["received"], "odd_overwritten": od["overwritten"],
                     "odd_dropped_bad": od["dropped_bad"], "odd_pending": od["pending"],
                     # what waited unread when the phase began: read, refused or replaced during the phase
                     "waiting_before": a["pending"], "waiting_before_odd": b["pending"]})
    restarts = {c.spec.name: c.restarts for c in app.children}
    alive = {c.spec.name: c.proc.poll() is None for c in app.children}
    log = (tmp_path / "modules.log").read_text()
    tracebacks = log.count("Traceback")
    table = ["| module | port | type | delivery | invalid sent | dropped_bad | overwritten | pending | "
             "odd sent | received | overwritten | crashes |", "|---" * 12 + "|"]
    for r in rows:
        table.append(f"| {r['module']} | `{r['port']}` | {r['type']} | {r['delivery']} | {r['invalid_sent']} | "
                     f"{r['dropped_bad']} | {r['overwritten']} | {r['pending']} | {r['odd_sent']} | "
                     f"{r['odd_received']} | {r['odd_overwritten']} | {0 if alive[r['process']] else 1} |")
    table += ["", "| RPC port | lines tried | replied fail | other replies |", "|---|---|---|---|"]
    for port, r in rpc.items():
        table.append(f"| `{port}` | {r['tried']} | {r['tried'] - len(r['bad'])} | {len(r['bad'])} |")
    refused = sum(1 for s in answers["statuses"] if 400 <= s < 500)
    table += ["", f"annotator `POST /api/answer`: {answers['tried']} malformed answers, {refused} refused with a "
              f"4xx; invalid phase {t_invalid:.1f} s, odd phase {t_odd:.1f} s, RPC and HTTP {t_rpc:.1f} s; "
              f"restarts {sum(restarts.values())}, tracebacks in the modules' output {tracebacks}"]
    (tmp_path / "fuzz_table.md").write_text("\n".join(table) + "\n")
    (tmp_path / "fuzz_table.json").write_text(json.dumps({"ports": rows, "rpc": rpc, "answers": answers,
                                                          "restarts": restarts}, indent=1, default=str))
    print("\n" + "\n".join(table))

    assert all(alive.values()) and not any(restarts.values()), (alive, restarts)
    assert tracebacks == 0, [ln for ln in log.splitlines() if "Error" in ln or "Traceback" in ln][:40]
    for r in rows:
        # every payload accounted: the counters grew by what arrived (the unread ones of before, read or replaced
        # now, were already counted as pending); nothing invalid received, nothing odd refused, but for what
        # waited unread at the phase's start (a real message before the fuzz, an invalid one before the odd)
        assert (r["received_invalid"] + r["dropped_bad"] + r["overwritten"] + r["pending"] == r["invalid_sent"]
                and r["received_invalid"] <= r["waiting_before"]), r
        assert (r["odd_received"] + r["odd_dropped_bad"] + r["odd_overwritten"] + r["odd_pending"] == r["odd_sent"]
                and r["odd_dropped_bad"] <= r["waiting_before_odd"]), r
    assert {k: r["bad"] for k, r in rpc.items() if r["bad"]} == {}
    assert refused == answers["tried"], sorted(set(answers["statuses"]))
    web = {k: web_after["web"]["refused"].get(k, 0) - web_before["web"]["refused"].get(k, 0)
           for k in web_after["web"]["refused"]}
    queue = {k: web_after["queue"]["refused"].get(k, 0) - web_before["queue"]["refused"].get(k, 0)
             for k in web_after["queue"]["refused"]}
    assert sum(web.values()) + sum(queue.values()) == answers["tried"], (web, queue)

    # still does its job
    after_replies = replies_naming(node, obj, blobs)
    assert f"ok It is the {spoken}" in after_replies, after_replies
