"""The annotation page in a real headless Chromium (Debian's /usr/bin/chromium, driven by playwright), against
the annotator module as a real process on a real router: the test publishes the requests on a port
connected to ``/annotator/ask:i`` and reads ``/annotator/reply:o``, as the tracker would, and serves the RPC
ports of a fake manager and tracker (``status``, ``stats``, ``interrupt``) that the module's viewer asks; the
selector's is served only while the viewer's test needs it (before, it is a peer that does not answer).

Why one file of 440 lines: one router, one annotator and one browser serve the whole file (starting them takes
seconds); every test uses its own request ids and leaves no request open. ``pytest --screenshots docs/img``
also writes the PNGs of ``docs/annotator.md``.
"""
from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from r1det.bus import (
    Annotation,
    AnnotationRequest,
    Bottle,
    BusConfig,
    Detections,
    Image,
    InPort,
    Node,
    OutPort,
    RpcClient,
    connect,
    encode,
    names,
)
from tests.helpers import Processes, connectable, free_port, reframe, wait_until

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(),
                                reason="needs Debian's Chromium at /usr/bin/chromium (apt-get install chromium)")
W, H = 320, 240
CLASSES = ["mug", "cup", "ball", "box"]
TABLET = {"width": 1024, "height": 768}
#: what the fake peers answer (the shapes of the real manager's status and selector's and tracker's stats)
MANAGER = {"module": "manager", "state": "weakly_supervised_train", "paused": None,
           "exploration": {"step": 3, "steps": 12, "name": "table"}, "known": ["mug", "ball"]}
TRACKER = {"propagating": True, "asks": 9, "answered_by_tracker": 7, "sent_to_human": 2, "human_answers": 1}
SELECTOR = {"active": True, "seen": 57, "asked": {"no_box": 2, "low_box": 5, "low_score": 2, "total": 9},
            "self_labelled": 41, "skipped": 7}


@dataclass
class App:
    node: Node
    url: str
    token: str
    ask: OutPort
    dets: OutPort
    view: OutPort
    speak: OutPort
    voice: OutPort
    replies: InPort[Annotation]
    cmds: InPort[Bottle]
    rpc: RpcClient
    interrupts: list[str]
    peers: dict[str, dict]                 # what the fake manager and tracker answer ("manager", "tracker")

    def request(self, rid: str, boxes, labels, seq: int = 7) -> AnnotationRequest:
        """Publish a request for a W x H frame (a gradient, so the screenshots show something)."""
        y, x = np.mgrid[0:H, 0:W]
        rgb = np.stack([x * 255 // W, y * 255 // H, np.full_like(x, 90)], -1).astype(np.uint8)
        req = AnnotationRequest(seq=seq, request_id=rid, image=Image.rgb(rgb, seq=seq),
                                boxes=np.asarray(boxes, np.float32).reshape(-1, 4), labels=list(labels),
                                scores=np.full(len(labels), 0.4, np.float32), reason="low_box")
        self.ask.write(req)
        return req

    def no_reply(self) -> None:
        """Nothing reached the bus (a bounded wait for a reply that must not come)."""
        assert self.replies.read(timeout=0.5) is None


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("annotator")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs = Processes(endpoint, tmp)
    procs.start("server", "--listen", endpoint)
    wait_until(lambda: connectable(port), 15, what="router")
    try:
        with Node("pytest", BusConfig(connect=(endpoint,), namespace="test")) as node:
            interrupts: list[str] = []
            peers = {"manager": dict(MANAGER), "tracker": dict(TRACKER)}

            def tracker(line: str) -> str:
                if line == "stats":
                    return "ok " + json.dumps(peers["tracker"])
                interrupts.append(line)
                return "ok withdrew"
            node.rpc_server("/t/tracker/rpc", tracker)
            node.rpc_server("/t/manager/rpc", lambda line: "ok " + json.dumps(peers["manager"]))
            proc = procs.module("annotator", "interrupt_rpc=/t/tracker/rpc", "manager_rpc=/t/manager/rpc",
                                "selector_rpc=/t/selector/rpc", "tracker_rpc=/t/tracker/rpc", "status_period=0.2",
                                node=node)

            def printed_url():
                m = re.search(r"annotator: open (http://127\.0\.0\.1:\d+/\?token=(\S+))", proc.log_path.read_text())
                return m and (m.group(1), m.group(2))
            url, token = wait_until(printed_url, 10, what="the URL printed at start-up")
            outs = {}
            for name, typ, dst in (("ask", AnnotationRequest, "ask"), ("dets", Detections, "dets"),
                                   ("view", Image, "view"), ("speak", Bottle, "speak"), ("voice", Bottle, "cmd")):
                outs[name] = node.out_port(f"/t/{name}:o", typ, strict=name in ("ask", "speak", "voice"))
                assert connect(node, f"/t/{name}:o", f"/annotator/{dst}:i")["ok"]
            replies = node.in_port("/t/reply:i", Annotation, strict=True, connect=["/annotator/reply:o"])
            cmds = node.in_port("/t/cmd:i", Bottle, strict=True, connect=["/annotator/cmd:o"])
            for out in outs.values():
                wait_until(out.has_readers, what=f"{out.name} connected")
            app = App(node, url, token, replies=replies, cmds=cmds, rpc=node.rpc_client("/annotator/rpc"),
                      interrupts=interrupts, peers=peers, **outs)
            app.dets.write(Detections(image_seq=1, boxes=[[10, 10, 60, 50]], scores=[0.9], labels=["mug"],
                                      classes=CLASSES, width=W, height=H))
            wait_until(lambda: app.rpc.ask("status")["ports"]["/annotator/dets:i"]["received"] == 1,
                       what="the class list received")
            yield app
            t0 = time.monotonic()
            assert app.rpc.call("quit") == "ok bye"               # the web server stops with the module
            assert proc.wait(timeout=5) == 0 and time.monotonic() - t0 < 2.0
    finally:
        procs.stop_all()


@pytest.fixture(autouse=True)
def no_request_left(app):
    """Each test starts with no open request; one a failed test left is withdrawn (and shown)."""
    yield
    left = app.rpc.call("withdraw all")
    assert left == "ok withdrew []", f"a test left requests open: {left}"


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture
def screenshots(request) -> Path | None:
    folder = request.config.getoption("--screenshots")
    return Path(folder) if folder else None


def open_page(browser: Browser, app: App, touch: bool = False) -> Page:
    context = browser.new_context(viewport=TABLET, has_touch=touch, device_scale_factor=1)
    page = context.new_page()
    page.goto(app.url)
    page.wait_for_selector("#connection.ok")
    return page


def origin(page: Page, rid: str):
    """A function from image pixels of request ``rid`` to the screen (CSS px). The page zooms a small image
    by a whole factor (320x240 is shown twice as large on a 1024x768 tablet)."""
    page.wait_for_selector(f'svg#editor[data-request="{rid}"]')
    box = page.locator("#editor").bounding_box()
    assert box is not None
    zoom = box["width"] / W
    assert zoom == int(zoom) >= 1 and box["height"] == zoom * H, box

    def at(x: float, y: float) -> tuple[float, float]:
        return box["x"] + zoom * x, box["y"] + zoom * y
    return at


def drag(page: Page, start: tuple[float, float], end: tuple[float, float]) -> None:
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=4)
    page.mouse.up()


def centre(page: Page, selector: str) -> tuple[float, float]:
    b = page.locator(selector).bounding_box()
    assert b is not None
    return b["x"] + b["width"] / 2, b["y"] + b["height"] / 2


def test_edits_with_the_mouse_reach_the_tracker_exactly(app, browser, screenshots):
    page = open_page(browser, app)
    app.request("m-1", [[20, 30, 100, 110], [150, 40, 220, 120], [240, 150, 300, 220]], ["mug", "cup", "ball"])
    at = origin(page, "m-1")
    assert page.locator("#boxes g.box").count() == 3 and page.locator("#classes button").count() == len(CLASSES)
    page.fill("#name", "alice")
    page.mouse.click(*at(60, 70))                                 # select the mug
    if screenshots:
        page.screenshot(path=str(screenshots / "annotator-queue.png"))
    drag(page, centre(page, '[data-handle="se"]'), at(115, 120))   # its corner: +15, +10
    drag(page, at(185, 80), at(175, 100))             # move the cup: -10, +20
    page.fill("#label", "bottle")                                       # and call it a bottle (a new class)
    page.press("#label", "Enter")
    page.mouse.click(*at(270, 185))                               # delete the ball
    page.click("#delete")
    page.click("#add")                                                  # add a box, then call it a box
    drag(page, at(30, 150), at(90, 200))
    page.click('#classes button[data-label="box"]')
    assert page.locator("#boxes g.box").count() == 3
    page.click("#submit")
    reply = app.replies.read(timeout=10)
    assert reply is not None and (reply.request_id, reply.image_seq, reply.annotator) == ("m-1", 7, "human:alice")
    assert reply.boxes.tolist() == [[20, 30, 115, 120], [140, 60, 210, 140], [30, 150, 90, 200]]
    assert reply.labels == ["mug", "bottle", "box"]
    page.wait_for_selector("#notice:has-text('Sent 3 boxes for m-1')")
    assert page.locator("#empty").is_visible()
    page.context.close()


def test_the_first_answer_wins_and_the_other_page_sees_the_request_withdrawn(app, browser):
    first, second = open_page(browser, app), open_page(browser, app)
    app.request("w-1", [[20, 30, 100, 110]], ["mug"])
    origin(first, "w-1")
    origin(second, "w-1")
    first.fill("#name", "alice")
    first.click("#nothing")                                             # "nothing here": an empty annotation
    reply = app.replies.read(timeout=10)
    assert reply is not None and reply.request_id == "w-1" and reply.labels == [] and reply.boxes.shape == (0, 4)
    second.wait_for_selector("#notice:has-text('Request w-1 withdrawn: answered by human:alice')")
    assert second.locator("#empty").is_visible() and second.locator("#requests li").count() == 0
    late = second.request.post(app.url.split("?")[0] + "api/answer",
                               data={"request_id": "w-1", "annotator": "bob", "boxes": [], "labels": []})
    assert late.status == 409 and "answered by human:alice" in late.json()["error"]
    app.no_reply()
    first.context.close()
    second.context.close()


def test_edits_by_touch_on_a_tablet(app, browser):
    page = open_page(browser, app, touch=True)
    cdp = page.context.new_cdp_session(page)

    def touch(kind: str, x: float | None = None, y: float | None = None) -> None:
        points = [] if x is None else [{"x": x, "y": y}]
        cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points})

    def swipe(start, end) -> None:
        touch("touchStart", *start)
        for k in range(1, 5):
            touch("touchMove", start[0] + (end[0] - start[0]) * k / 4, start[1] + (end[1] - start[1]) * k / 4)
        touch("touchEnd")

    app.request("t-1", [[20, 30, 100, 110], [150, 40, 220, 120]], ["mug", "cup"])
    at = origin(page, "t-1")
    page.fill("#name", "carol")
    page.touchscreen.tap(*at(185, 80))                            # select the cup
    page.wait_for_selector('#boxes g.selected[data-label="cup"]')
    swipe(centre(page, '[data-handle="nw"]'), at(140, 35))     # its corner: -10, -5
    page.wait_for_selector('#boxes g.selected[data-label="cup"] rect[x="140"][y="35"]')
    swipe(at(60, 70), at(80, 60))                      # move the mug: +20, -10
    page.wait_for_selector('#boxes g.selected[data-label="mug"] rect[x="40"][y="20"]')
    page.touchscreen.tap(*centre(page, '#classes button[data-label="ball"]'))
    page.wait_for_selector('#boxes g.selected[data-label="ball"]')   # a tap's click comes a moment later
    page.touchscreen.tap(*centre(page, "#add"))
    page.wait_for_selector("#editor.adding")
    swipe(at(200, 150), at(260, 230))                 # a new box, labelled as the last
    page.wait_for_selector('#boxes g.selected[data-label="ball"] rect[x="200"][y="150"]')
    page.touchscreen.tap(*at(185, 80))                            # the cup again: delete it
    page.wait_for_selector('#boxes g.selected[data-label="cup"]')
    page.touchscreen.tap(*centre(page, "#delete"))
    page.wait_for_function("document.querySelectorAll('#boxes g.box').length === 2")
    page.touchscreen.tap(*centre(page, "#submit"))
    reply = app.replies.read(timeout=10)
    assert reply is not None and reply.annotator == "human:carol"
    assert reply.boxes.tolist() == [[40, 20, 120, 100], [200, 150, 260, 230]] and reply.labels == ["ball", "ball"]
    page.context.close()


def test_a_bad_answer_from_the_page_is_shown_and_nothing_reaches_the_bus(app, browser):
    page = open_page(browser, app)
    app.request("b-1", [[20, 30, 100, 110]], ["mug"])
    origin(page, "b-1")
    page.fill("#name", "not a name")
    page.click("#submit")
    page.wait_for_selector("#error:has-text('refused (400): annotator must be a name')")
    app.no_reply()
    page.fill("#name", "dave")
    page.click("#submit")                                               # the request stayed open
    reply = app.replies.read(timeout=10)
    assert reply is not None and reply.request_id == "b-1" and reply.labels == ["mug"]
    page.context.close()


def test_bad_answers_posted_directly_get_4xx_with_a_reason(app, browser):
    api = browser.new_context().request
    url = app.url.split("?")[0] + "api/answer"
    headers = {"X-Token": app.token, "Content-Type": "application/json"}
    app.request("d-1", [[20, 30, 100, 110]], ["mug"])
    wait_until(lambda: app.rpc.ask("stats")["queue"]["open"] == 1, what="the request queued")
    before = app.rpc.ask("stats")

    def post(body: str):  # bytes: playwright would send a string that is not JSON as a JSON string
        return api.post(url, data=body.encode(), headers=headers)

    good = {"request_id": "d-1", "annotator": "eve", "boxes": [[1, 2, 30, 40]], "labels": ["mug"]}
    cases = [
        (json.dumps({**good, "boxes": [[1, 2, 330, 40]]}), 400, "outside the 320x240 image"),
        (json.dumps(good).replace("30, 40", "NaN, 40"), 400, "finite"),
        (json.dumps({**good, "labels": ["a/b"]}), 400, "labels must be"),
        (json.dumps({**good, "labels": ["soda can"]}), 400, "labels must be"),
        (json.dumps({**good, "request_id": "nope"}), 404, "no request 'nope'"),
        ("{not json", 400, "not JSON"),
        (json.dumps({**good, "labels": ["x" * 100_000]}), 413, "larger than"),
    ]
    for body, status, reason in cases:
        r = post(body)
        assert r.status == status and reason in r.json()["error"], (body[:80], r.status, r.text()[:200])
    app.no_reply()
    after = app.rpc.ask("stats")
    refused = {k: after["queue"]["refused"].get(k, 0) - before["queue"]["refused"].get(k, 0)
               for k in ("bad_boxes", "bad_labels", "unknown_id")}
    assert refused == {"bad_boxes": 2, "bad_labels": 2, "unknown_id": 1}
    for k in ("not_json", "body_too_large"):
        assert after["web"]["refused"][k] == before["web"]["refused"].get(k, 0) + 1
    assert post(json.dumps(good)).status == 200                        # the request was still open
    reply = app.replies.read(timeout=10)
    assert reply is not None and reply.boxes.tolist() == [[1, 2, 30, 40]]
    assert post(json.dumps(good)).status == 409                        # answered already
    app.no_reply()
    api.dispose()


def test_without_the_token_nothing_is_served(app, browser):
    api = browser.new_context().request
    base = app.url.split("?")[0]
    for path in ("", "static/app.js", "api/frame", "ws", "api/requests/m-1/image"):
        r = api.get(base + path)
        assert r.status == 401 and r.text() == "401: a token is required\n", path
        r = api.get(base + path + "?token=wrong")
        assert r.status == 403 and r.text() == "403: wrong token\n", path
    r = api.post(base + "api/answer", data="{}")
    assert r.status == 401
    assert api.get(base + "static/app.js", headers={"X-Token": app.token}).status == 200
    api.dispose()


def test_an_unanswered_request_times_out_and_is_reported(app, browser):
    page = open_page(browser, app)
    assert app.rpc.call("set timeout 1") == "ok timeout = 1.0"
    try:
        app.request("o-1", [[20, 30, 100, 110]], ["mug"])
        origin(page, "o-1")
        page.wait_for_selector("#notice:has-text('Request o-1 withdrawn: timed out')", timeout=10_000)
        cmd = app.cmds.read(timeout=5)
        assert cmd is not None and cmd.values[:2] == ["unanswered", "o-1"]
        wait_until(lambda: app.interrupts == ["interrupt"], what="the tracker interrupted")
        assert app.rpc.ask("stats")["queue"]["timed_out"] == 1
    finally:
        assert app.rpc.call("set timeout 120").startswith("ok")
    page.context.close()


def test_the_live_viewer_shows_the_latest_frame_with_its_detections_and_speech(app, browser, screenshots):
    page = open_page(browser, app)
    page.click("#tab-viewer")
    y, x = np.mgrid[0:H, 0:W]
    for seq in (41, 42):
        rgb = np.stack([x * 255 // W, np.full_like(x, 60), y * 255 // H], -1).astype(np.uint8)
        app.view.write(Image.rgb(rgb, seq=seq))
    app.dets.write(Detections(image_seq=42, boxes=[[40, 50, 150, 160], [180, 60, 290, 200]], scores=[0.91, 0.55],
                              labels=["mug", "ball"], classes=CLASSES, width=W, height=H))
    app.speak.write(Bottle(values=["I see a mug and a ball"]))
    page.wait_for_selector("#speech li:has-text('I see a mug and a ball')")
    app.view.write(Image.rgb(np.zeros((H, W, 3), np.uint8) + 30, seq=43))
    page.wait_for_selector('#frame[data-seq="43"]')
    app.view.write(Image.rgb(rgb, seq=44))
    page.wait_for_selector("#frame-info:has-text('frame 44, 2 detections on frame 42')")
    pixel = page.evaluate("() => Array.from(document.getElementById('frame').getContext('2d')"
                          ".getImageData(40, 100, 1, 1).data)")
    assert pixel[2] > 200 and pixel[0] < 100                           # the box's blue edge, drawn on the page
    # the robot's state and counts, as the module's poller read them from the fake peers' RPC ports
    page.wait_for_selector("#robot-state:text-is('robot: weakly supervised train, exploration step 3/12')")
    assert page.locator("#robot-state").get_attribute("data-state") == "weakly_supervised_train"
    page.wait_for_selector('#counts [data-count="tracker.answered"] td.n:text-is("7")')
    assert page.locator('#counts [data-count="tracker.to_human"] td.n').inner_text() == "2"
    page.wait_for_selector('#counts [data-count="selector.error"]:has-text("not reachable")')  # nobody serves it
    assert app.rpc.ask("stats")["peers"]["selector"]["unreachable"] > 0
    selector = app.node.rpc_server("/t/selector/rpc", lambda line: "ok " + json.dumps(SELECTOR))
    try:
        page.wait_for_selector('#counts [data-count="selector.seen"] td.n:text-is("57")')
        assert [page.locator(f'#counts [data-count="selector.{k}"] td.n').inner_text()
                for k in ("asked", "self_labelled")] == ["9", "41"]
        app.peers["manager"] = {**MANAGER, "paused": "no_tracks", "exploration": {"step": 4, "steps": 12}}
        app.peers["tracker"] = {**TRACKER, "sent_to_human": 3}
        page.wait_for_selector("#robot-state:text-is('robot: weakly supervised train, exploration step 4/12, "
                               "paused (no_tracks)')")
        page.wait_for_selector('#counts [data-count="tracker.to_human"] td.n:text-is("3")')
        later = open_page(browser, app)                                # a page opened now: the latest at once
        later.click("#tab-viewer")
        later.wait_for_selector('#counts [data-count="tracker.to_human"] td.n:text-is("3")')
        later.context.close()
        if screenshots:
            page.screenshot(path=str(screenshots / "annotator-viewer.png"))
    finally:
        selector.close()
        app.peers.update(manager=dict(MANAGER), tracker=dict(TRACKER))
    app.request("l-1", [[20, 30, 100, 110]], ["mug"])                  # a request while the queue is hidden
    page.wait_for_selector("#queue-count:text-is('1')")
    page.click("#tab-queue")
    origin(page, "l-1")                                                # laid out when shown: zoomed 2x
    assert app.rpc.call("withdraw l-1") == 'ok withdrew ["l-1"]'
    assert app.rpc.call("withdraw l-1") == "fail no open request l-1; open: []"  # a mistyped or ended id
    page.context.close()


def test_garbage_and_bad_requests_on_the_bus_are_dropped_and_counted(app, browser):
    import zenoh

    page = open_page(browser, app)
    before = app.rpc.ask("status")
    key = names.data_key(app.node.namespace, "/t/ask:o")                 # the key /annotator/ask:i listens to
    first = app.request("g-0", [[1, 2, 3, 4]], ["mug"])                 # queued and shown
    for payload in (b"garbage", encode(Bottle(values=["hi"])), reframe(encode(first), lambda m: m.update(boxes=None))):
        app.node.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    app.ask.write(AnnotationRequest(request_id="", image=Image.rgb(np.zeros((H, W, 3), np.uint8), seq=1)))
    app.ask.write(AnnotationRequest(request_id="g-1", image=Image.depth(np.ones((H, W), np.float32), seq=1)))
    app.request("g-0", [[1, 2, 3, 4]], ["cup"])                        # the same id again
    wait_until(lambda: app.rpc.ask("status")["queue"]["refused"].get("duplicate", 0)
               > before["queue"]["refused"].get("duplicate", 0), what="the repeated id refused")
    after = app.rpc.ask("status")
    assert after["ports"]["/annotator/ask:i"]["dropped_bad"] == before["ports"]["/annotator/ask:i"]["dropped_bad"] + 3
    assert after["queue"]["refused"]["bad_request"] == before["queue"]["refused"].get("bad_request", 0) + 2
    assert after["queue"]["open"] == 1
    page.wait_for_selector('svg#editor[data-request="g-0"]')
    assert page.locator("#requests li").count() == 1
    assert page.locator("#boxes g.box").get_attribute("data-label") == "mug"
    assert app.rpc.call("withdraw g-0") == 'ok withdrew ["g-0"]'
    page.wait_for_selector("#notice:has-text('Request g-0 withdrawn: withdrawn by the robot')")
    page.context.close()


def test_skip_shows_the_next_request_and_keeps_this_one_for_later(app, browser):
    page = open_page(browser, app)
    app.request("s-1", [[20, 30, 100, 110]], ["mug"])
    app.request("s-2", [[150, 40, 220, 120]], ["cup"], seq=8)
    origin(page, "s-1")
    page.wait_for_selector("#queue-count:text-is('2')")
    page.click("#skip")
    origin(page, "s-2")
    assert page.locator("#requests li").all_inner_texts() == ["s-2 (1 boxes) low_box", "s-1 (1 boxes) low_box"]
    page.click("#skip")
    origin(page, "s-1")
    assert app.rpc.call("withdraw all") == 'ok withdrew ["s-1", "s-2"]'
    page.wait_for_selector("#empty")
    page.context.close()


def test_spoken_commands_drive_the_page(app, browser):
    page = open_page(browser, app)
    app.request("v-1", [[20, 30, 100, 110], [150, 40, 220, 120]], ["mug", "cup"])
    at = origin(page, "v-1")
    page.fill("#name", "grace")

    def say(*words: str, then: str) -> None:
        app.voice.write(Bottle(values=list(words)))
        page.wait_for_selector(then)
    say("select", then='#boxes g.selected[data-label="mug"]')
    say("select", then='#boxes g.selected[data-label="cup"]')
    say("label", "ball", then='#boxes g.selected[data-label="ball"]')
    say("select", then='#boxes g.selected[data-label="mug"]')
    say("delete", then="#delete:disabled")
    say("add", then="#editor.adding")
    drag(page, at(30, 150), at(90, 200))
    say("label", "box", then='#boxes g.selected[data-label="box"]')
    before = app.rpc.ask("stats")["commands"]["refused"]
    app.voice.write(Bottle(values=["label", "soda can"]))               # not a class name: refused
    app.voice.write(Bottle(values=["jump"]))
    wait_until(lambda: app.rpc.ask("stats")["commands"]["refused"] == before + 2, what="two commands refused")
    app.voice.write(Bottle(values=["done"]))
    reply = app.replies.read(timeout=10)
    assert reply is not None and (reply.request_id, reply.annotator) == ("v-1", "human:grace")
    assert reply.boxes.tolist() == [[150, 40, 220, 120], [30, 150, 90, 200]] and reply.labels == ["ball", "box"]
    page.context.close()
