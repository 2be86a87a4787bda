"""Real module processes on loopback: images and detections flow, connections change live,
the registry follows processes, bad input is dropped and counted, modules stop cleanly."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from r1det.bus import Detections, Image, RpcError, connect, encode, list_ports, names
from tests.helpers import drain, make_frames, reframe, wait_until


@pytest.fixture
def pipeline(procs, node, tmp_path):
    frames = make_frames(tmp_path / "frames")
    cam = procs.module("camera", f"source={frames}", "rate=30", node=node)
    blob = procs.module("blobber", node=node)
    res = connect(node, "/camera/depthImage:o", "/blobExtractor/depth:i")
    assert res["ok"], res
    return cam, blob


def test_two_modules_exchange_images_and_detections(pipeline, node):
    rgb = node.in_port("/t/rgb:i", Image, strict=True, connect=["/camera/rgbImage:o"])
    dets = node.in_port("/t/dets:i", Detections, strict=True, connect=["/blobExtractor/roi:o"])
    images = {}
    for _ in range(20):
        m = rgb.read(timeout=5)
        assert m is not None and m.encoding == "rgb8" and m.data.shape == (240, 320, 3)
        images[m.seq] = m
    got = [dets.read(timeout=5) for _ in range(10)]
    for d in got:
        assert d is not None and d.labels == ["blob"]
        x1, y1, x2, y2 = d.boxes[0]
        # the camera's frame index decides where the near rectangle is: the box must follow it
        i = d.image_seq % 6
        assert (x1, y1, x2, y2) == (100 + 5 * i, 100, 150 + 5 * i, 140)
    # boxes carry the seq of the depth frame, which equals the seq of the RGB frame of that instant
    assert any(d.image_seq in images for d in got)


def test_connect_and_disconnect_on_a_live_system_change_what_arrives(pipeline, node, procs):
    dets = node.in_port("/t/dets:i", Detections, connect=["/blobExtractor/roi:o"])
    assert dets.read(timeout=5) is not None
    out = subprocess.run([sys.executable, "-m", "r1det", "disconnect", "/camera/depthImage:o",
                          "/blobExtractor/depth:i"], env=procs.env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    drain(dets, quiet=0.5, what="detections after disconnect")  # those already in flight
    assert dets.read(timeout=1.0) is None, "detections still arrive after disconnect"
    out = subprocess.run([sys.executable, "-m", "r1det", "connect", "/camera/depthImage:o", "/blobExtractor/depth:i"],
                         env=procs.env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert dets.read(timeout=5) is not None
    # connecting ports of different types is refused with a reason
    bad = connect(node, "/camera/depthImage:o", "/t/dets:i")
    assert not bad["ok"] and "expects Detections" in bad["error"]
    assert not connect(node, "/nope:o", "/t/dets:i")["ok"]


def test_name_list_shows_live_ports_and_drops_killed_module(pipeline, node, procs):
    cam, blob = pipeline
    out = subprocess.run([sys.executable, "-m", "r1det", "name", "list"], env=procs.env, capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    row = next(line.split() for line in lines if line.startswith("/blobExtractor/roi:o"))
    assert row == ["/blobExtractor/roi:o", "out", "Detections", "blobber"]
    assert any(line.startswith("/camera/rpc ") for line in lines)
    blob.send_signal(signal.SIGKILL)
    blob.wait()
    wait_until(lambda: not any(p.module == "blobber" for p in list_ports(node)), 15, what="blobber ports gone")
    assert any(p.module == "camera" for p in list_ports(node))


def test_rpc_builtins_unknown_command_and_missing_port(pipeline, node):
    client = node.rpc_client("/blobber/rpc")
    help_text = client.call("help")
    assert help_text.startswith("ok") and "set <param> <value>" in help_text and "quit" in help_text
    status = client.ask("status")
    assert status["module"] == "blobber" and "/blobExtractor/depth:i" in status["ports"]
    reply = client.call("fly away")
    assert reply.startswith("fail unknown command 'fly away'") and "set" in reply and "help" in reply
    assert client.call("set min_area 50") == "ok min_area = 50"
    assert client.call("set min_area -5").startswith("fail")
    assert client.call("set colour red").startswith("fail unknown parameter")
    t0 = time.monotonic()
    with pytest.raises(RpcError, match="no RPC port /ghost/rpc"):
        node.rpc_client("/ghost/rpc", timeout=3).call("help")
    assert time.monotonic() - t0 < 3.5


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.one_of(
    st.binary(max_size=4096),
    # well-framed depth images whose announced size does not match their data
    st.tuples(st.integers(-5, 64), st.integers(-5, 64)).filter(lambda wh: wh != (2, 2)).map(
        lambda wh: reframe(encode(Image.depth(np.zeros((2, 2), np.float32))),
                           lambda m: m.update(width=wh[0], height=wh[1]))),
    st.just("huge"),  # replaced below by 70 MB, over the 64 MB payload limit (kept out of hypothesis' repr)
    st.just("detections"),  # a valid message of the wrong type
))
def test_garbage_on_a_real_module_port_is_dropped_and_counted(pipeline, node, payload):
    key = names.data_key(node.namespace, "/camera/depthImage:o")  # the blobber listens to this key
    client = node.rpc_client("/blobber/rpc")
    camera = node.rpc_client("/camera/rpc")
    # pause the camera: on a latest-only port a valid frame arriving right behind the garbage would
    # replace it unread (counted as overwritten, not as bad)
    assert camera.call("pause") == "ok paused"
    before = client.ask("status")["dropped_bad"]
    if payload == "huge":
        payload = b"\x00" * (70 * 1024 * 1024)
    elif payload == "detections":
        payload = encode(Detections(image_seq=0))
    import zenoh

    node.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    wait_until(lambda: client.ask("status")["dropped_bad"] > before, 10, what="drop counted")
    assert camera.call("resume") == "ok resumed"
    # still alive and still working on valid frames
    dets = node.in_port("/t/after:i", Detections, connect=["/blobExtractor/roi:o"])
    try:
        assert dets.read(timeout=5) is not None
    finally:
        dets.close()
        node.forget(dets)


def test_quit_and_sigint_stop_a_module_within_two_seconds(procs, node, tmp_path):
    frames = make_frames(tmp_path / "frames")
    cam = procs.module("camera", f"source={frames}", node=node)
    t0 = time.monotonic()
    assert node.rpc_client("/camera/rpc").call("quit") == "ok bye"
    assert cam.wait(timeout=5) == 0
    assert time.monotonic() - t0 < 2.0
    blob = procs.module("blobber", node=node)
    t0 = time.monotonic()
    blob.send_signal(signal.SIGINT)
    assert blob.wait(timeout=5) == 0
    assert time.monotonic() - t0 < 2.0


def test_bad_configuration_is_a_clear_error(procs):
    p = procs.start("module", "camera", "--set", "source=/does/not/exist")
    assert p.wait(timeout=30) == 2
    assert "neither a webcam index, a video file nor a folder" in p.log_path.read_text()
    p = procs.start("module", "blobber", "--set", "colour=red")
    assert p.wait(timeout=30) == 2
    assert "unknown settings ['colour']" in p.log_path.read_text()
