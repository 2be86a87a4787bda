"""The refinement's human loop with a person on the page, and annotation by voice through the manager.

First test: the annotation tracker and the annotator as real processes, a real headless Chromium as the
person. The tracker has no tracks, so it asks a human and pauses the exploration; the person draws the two
objects on the page; the tracker forwards exactly those boxes to the detector as a human answer and resumes.
A second ask that nobody answers times out on the annotator, which interrupts the tracker
(``interrupt_rpc``): the exploration resumes without waiting for the tracker's own ``human_timeout``.

Second test: the manager and the annotator as real processes; sentences told to the manager ("let me select
one object", "it is a ball", "delete it", "annotation completed") edit and submit the page's annotation.

Both also check the live viewer against the real peers' RPC replies: the tracker's counts, the manager's state."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from r1det.bus import Annotation, AnnotationRequest, Bottle, Image, Node, connect
from tests.helpers import wait_until

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(),
                                reason="needs Debian's Chromium at /usr/bin/chromium (apt-get install chromium)")
NAME = "AnnotationsPropagator"
W, H = 320, 240


def scene(t: int) -> np.ndarray:
    img = np.full((H, W, 3), 110, np.uint8)
    img[60:100, 40 + 2 * t:80 + 2 * t] = (200, 40, 40)
    img[140:170, 220 - 2 * t:260 - 2 * t] = (40, 60, 210)
    return img


def ask(t: int) -> AnnotationRequest:
    return AnnotationRequest(seq=t, stamp=float(t), request_id=f"ws-{t}", image=Image.rgb(scene(t), seq=t),
                             boxes=np.zeros((0, 4), np.float32), labels=[], scores=[], reason="no_box: 0 boxes")


def test_a_person_on_the_page_answers_the_tracker(procs, node):
    procs.module("tracker", "human_timeout=600", name=NAME, node=node)
    annotator = procs.module("annotator", f"interrupt_rpc=/{NAME}/rpc", f"tracker_rpc=/{NAME}/rpc",
                             "status_period=0.2", node=node)
    for src, dst in ((f"/{NAME}/ask:o", "/annotator/ask:i"), ("/annotator/reply:o", f"/{NAME}/reply:i"),
                     (f"/{NAME}/withdraw:o", "/annotator/withdraw:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    frames = node.out_port("/t/frames:o", Image, strict=True)
    asks = node.out_port("/t/asks:o", AnnotationRequest, strict=True)
    for src, dst in (("/t/frames:o", f"/{NAME}/image:i"), ("/t/asks:o", f"/{NAME}/ask:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    to_detector = node.in_port("/t/ann:i", Annotation, strict=True, connect=[f"/{NAME}/annotations:o"])
    explore = node.in_port("/t/explore:i", Bottle, strict=True, connect=[f"/{NAME}/exploration:o"])
    for port in (frames, asks):
        wait_until(port.has_readers, what=f"the tracker reads {port.name}")
    tracker = node.rpc_client(f"/{NAME}/rpc", timeout=10)
    assert tracker.call("propagate") == "ok propagating"
    url = wait_until(lambda: re.search(r"annotator: open (\S+)", annotator.log_path.read_text()), 10,
                     what="the URL printed").group(1)

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        page = browser.new_context(viewport={"width": 1024, "height": 768}).new_page()
        page.goto(url)
        page.wait_for_selector("#connection.ok")
        frames.write(Image.rgb(scene(0), seq=0))
        asks.write(ask(0))                                             # no tracks: a human is asked
        page.wait_for_selector('svg#editor[data-request="ws-0"]')
        assert explore.read(timeout=10).values == ["pause", "no_tracks"]
        box = page.locator("#editor").bounding_box()
        assert box is not None
        zoom = box["width"] / W

        def at(x, y):
            return box["x"] + zoom * x, box["y"] + zoom * y
        page.fill("#name", "frank")
        for (x1, y1, x2, y2), label in (((40, 60, 80, 100), "mug_1"), ((220, 140, 260, 170), "book_2")):
            page.click("#add")                                         # draw the object, then name it
            page.mouse.move(*at(x1, y1))
            page.mouse.down()
            page.mouse.move(*at(x2, y2), steps=4)
            page.mouse.up()
            page.fill("#label", label)
            page.press("#label", "Enter")
        page.click("#submit")
        fwd = wait_until(lambda: to_detector.read(timeout=1), 20, what="the person's answer forwarded")
        assert (fwd.request_id, fwd.annotator, fwd.image_seq) == ("ws-0", "human:frank", 0)
        assert fwd.boxes.tolist() == [[40, 60, 80, 100], [220, 140, 260, 170]] and fwd.labels == ["mug_1", "book_2"]
        assert fwd.image is not None and np.array_equal(fwd.image.data, scene(0))
        assert explore.read(timeout=10).values == ["resume"]
        # the viewer's counts, read from the real tracker's stats: one ask, sent to a human
        page.wait_for_selector('#counts [data-count="tracker.to_human"] td.n:text-is("1")', state="attached")
        assert page.locator('#counts [data-count="tracker.answered"] td.n').text_content() == "0"

        # the robot no longer needs an answer (the manager interrupts the tracker): the page is told at once
        assert tracker.call("stop") == "ok stopped" and tracker.call("propagate") == "ok propagating"  # no tracks
        frames.write(Image.rgb(scene(1), seq=1))
        asks.write(ask(1))
        page.wait_for_selector('svg#editor[data-request="ws-1"]')
        assert explore.read(timeout=10).values == ["pause", "no_tracks"]
        assert tracker.call("interrupt") == "ok withdrew ws-1"
        page.wait_for_selector("#notice:has-text('Request ws-1 withdrawn: withdrawn by the robot')")
        assert explore.read(timeout=10).values == ["resume"]
        annotator_rpc = node.rpc_client("/annotator/rpc")
        wait_until(lambda: annotator_rpc.ask("stats")["queue"]["withdrawn"] == 1, what="withdrawal counted")

        # a new object nobody draws: the annotator gives up after 1 s and interrupts the tracker
        assert annotator_rpc.call("set timeout 1").startswith("ok")
        frames.write(Image.rgb(scene(2), seq=2))
        asks.write(ask(2))
        page.wait_for_selector('svg#editor[data-request="ws-2"]')
        assert explore.read(timeout=10).values == ["pause", "no_tracks"]
        page.wait_for_selector("#notice:has-text('Request ws-2 withdrawn: timed out')")
        assert explore.read(timeout=10).values == ["resume"]           # the tracker was interrupted
        wait_until(lambda: annotator_rpc.ask("stats")["interrupts"]["called"] == 1, what="interrupt counted")
        assert tracker.ask("stats")["withdrawn"] == 2
        browser.close()


def open_page(p, url: str):
    browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
    page = browser.new_context(viewport={"width": 1024, "height": 768}).new_page()
    page.goto(url)
    page.wait_for_selector("#connection.ok")
    return browser, page


def printed_url(proc) -> str:
    return wait_until(lambda: re.search(r"annotator: open (\S+)", proc.log_path.read_text()), 10,
                      what="the URL printed").group(1)


def test_sentences_to_the_manager_edit_and_submit_the_page(procs, node: Node):
    procs.module("manager", node=node)                                 # alone: annotation needs no peer
    annotator = procs.module("annotator", "manager_rpc=/manager/rpc", "status_period=0.2", node=node)
    assert connect(node, "/manager/annotate:o", "/annotator/cmd:i")["ok"]
    asks = node.out_port("/t/asks:o", AnnotationRequest, strict=True)
    assert connect(node, "/t/asks:o", "/annotator/ask:i")["ok"]
    replies = node.in_port("/t/reply:i", Annotation, strict=True, connect=["/annotator/reply:o"])
    wait_until(asks.has_readers, what="the annotator reads the asks")
    manager = node.rpc_client("/manager/rpc", timeout=15)
    with sync_playwright() as p:
        browser, page = open_page(p, printed_url(annotator))
        page.click("#tab-viewer")                                      # the real manager's state, polled
        page.wait_for_selector("#robot-state[data-state='inference']:text-is('robot: inference')")
        page.click("#tab-queue")
        req = ask(0)
        req.boxes, req.labels, req.scores = (np.array([[40, 60, 80, 100], [220, 140, 260, 170]], np.float32),
                                             ["mug", "cup"], np.array([0.3, 0.2], np.float32))
        asks.write(req)
        page.wait_for_selector('svg#editor[data-request="ws-0"]')
        page.fill("#name", "heidi")

        def tell(sentence: str, answer: str, then: str) -> None:
            assert manager.call(sentence) == f"ok {answer}"
            page.wait_for_selector(then)
        tell("let me select one object", "I select the next box", '#boxes g.selected[data-label="mug"]')
        tell("it is a ball", "Ok, it is the ball", '#boxes g.selected[data-label="ball"]')
        tell("let me select one object", "I select the next box", '#boxes g.selected[data-label="cup"]')
        tell("delete it", "I delete the box", "#delete:disabled")
        assert manager.call("annotation completed") == "ok Thank you, I send the annotation"
        reply = replies.read(timeout=10)
        assert reply is not None and (reply.request_id, reply.annotator) == ("ws-0", "human:heidi")
        assert reply.boxes.tolist() == [[40, 60, 80, 100]] and reply.labels == ["ball"]
        browser.close()
