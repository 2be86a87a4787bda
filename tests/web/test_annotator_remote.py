"""A remote annotator (DESIGN §7): the robot's router and a laptop's on loopback, each checking passwords, the
laptop router joined to the robot's (``r1det server --connect <robot>``). The annotation tracker runs on the
robot router, the annotator module on the laptop router, logged in as the laptop's user; a person on the
annotator's page (a real headless Chromium) answers the tracker's ask, and the tracker, on the robot, forwards
exactly those boxes to the detector. The annotator without its password is refused by the laptop router."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from r1det.bus import Annotation, AnnotationRequest, BusConfig, Image, Node, connect
from tests.helpers import Processes, robot_and_laptop_routers, wait_until

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(),
                                reason="needs Debian's Chromium at /usr/bin/chromium (apt-get install chromium)")
NAME = "AnnotationsPropagator"
W, H = 320, 240


def scene() -> np.ndarray:
    img = np.full((H, W, 3), 110, np.uint8)
    img[60:100, 40:80] = (200, 40, 40)
    return img


@pytest.fixture
def two_routers(tmp_path):
    """(robot endpoint, laptop endpoint, processes with the robot's credentials in their environment)."""
    procs = Processes("tcp/127.0.0.1:0", tmp_path)
    del procs.env["R1DET_CONNECT"]  # each router's own listen endpoint, or --connect, says where it is
    try:
        robot, laptop = robot_and_laptop_routers(procs, tmp_path)
        yield robot, laptop, procs
    finally:
        procs.stop_all()


def on_the_laptop(procs: Processes, laptop: str, password: str, *sets: str):
    """``r1det module annotator`` started on the laptop router as its user ``annotator``."""
    robot_env = dict(procs.env)
    procs.env.update(R1DET_CONNECT=laptop, R1DET_USER="annotator", R1DET_PASSWORD=password)
    try:
        return procs.module("annotator", *sets)
    finally:
        procs.env = robot_env


def test_an_annotator_on_the_laptops_router_answers_the_robots_tracker(two_routers):
    robot, laptop, procs = two_routers
    refused = on_the_laptop(procs, laptop, "wrong")
    assert refused.wait(timeout=60) != 0
    log = refused.log_path.read_text()
    assert "user/password" in log and "Traceback" not in log, log

    with Node("robot-side", BusConfig(connect=(robot,), namespace="test", user="robot", password="r0b0t")) as node:
        procs.module("tracker", "human_timeout=600", name=NAME, node=node)
        annotator = on_the_laptop(procs, laptop, "4nn0")
        url = wait_until(lambda: re.search(r"annotator: open (\S+)", annotator.log_path.read_text()), 60,
                         what="the annotator's URL printed").group(1)
        for src, dst in ((f"/{NAME}/ask:o", "/annotator/ask:i"), ("/annotator/reply:o", f"/{NAME}/reply:i")):
            # found across the routers, the annotator's port on the laptop, the tracker's on the robot
            wait_until(lambda s=src, d=dst: connect(node, s, d)["ok"], 20, 0.5,
                       what=f"connect {src} {dst} across the routers")
        frames = node.out_port("/t/frames:o", Image, strict=True)
        asks = node.out_port("/t/asks:o", AnnotationRequest, strict=True)
        for src, dst in (("/t/frames:o", f"/{NAME}/image:i"), ("/t/asks:o", f"/{NAME}/ask:i")):
            assert connect(node, src, dst)["ok"], (src, dst)
        to_detector = node.in_port("/t/ann:i", Annotation, strict=True, connect=[f"/{NAME}/annotations:o"])
        for port in (frames, asks):
            wait_until(port.has_readers, what=f"the tracker reads {port.name}")
        tracker = node.rpc_client(f"/{NAME}/rpc", timeout=10)
        assert tracker.call("propagate") == "ok propagating"

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
            page = browser.new_context(viewport={"width": 1024, "height": 768}).new_page()
            page.goto(url)
            page.wait_for_selector("#connection.ok")
            frames.write(Image.rgb(scene(), seq=0))
            asks.write(AnnotationRequest(seq=0, stamp=0.0, request_id="ws-0", image=Image.rgb(scene(), seq=0),
                                         boxes=np.zeros((0, 4), np.float32), labels=[], scores=[],
                                         reason="no_box: 0 boxes"))
            page.wait_for_selector('svg#editor[data-request="ws-0"]')  # the tracker's ask, on the laptop's page
            box = page.locator("#editor").bounding_box()
            assert box is not None
            zoom = box["width"] / W
            page.fill("#name", "ivy")
            page.click("#add")
            page.mouse.move(box["x"] + zoom * 40, box["y"] + zoom * 60)
            page.mouse.down()
            page.mouse.move(box["x"] + zoom * 80, box["y"] + zoom * 100, steps=4)
            page.mouse.up()
            page.fill("#label", "mug_1")
            page.press("#label", "Enter")
            page.click("#submit")
            fwd = wait_until(lambda: to_detector.read(timeout=1), 20, what="the answer forwarded on the robot")
            browser.close()
        assert (fwd.request_id, fwd.annotator, fwd.image_seq) == ("ws-0", "human:ivy", 0)
        assert fwd.boxes.tolist() == [[40, 60, 80, 100]] and fwd.labels == ["mug_1"]
        assert tracker.ask("stats")["human_answers"] == 1
