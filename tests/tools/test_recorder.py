"""record then play reproduces the frames, their seq and stamp, and their timing."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from r1det.bus import Image, Node, admin
from r1det.tools.recorder import play
from tests.helpers import make_frames, wait_until


def test_record_then_play_reproduces_frames(procs, node, bus, tmp_path):
    frames = make_frames(tmp_path / "frames")
    procs.module("camera", f"source={frames}", "rate=20", "loop=false", "paused=true", "prefix=/cam2", name="cam2",
                 node=node)
    rec_dir = tmp_path / "rec"
    recorder = subprocess.Popen([sys.executable, "-m", "r1det", "record", "--ports", "/cam2/rgbImage:o",
                                 "/cam2/depthImage:o", "--dir", str(rec_dir), "--duration", "4"],
                                env=procs.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: all(admin(node, p, "info").get("readers") for p in ("/cam2/rgbImage:o", "/cam2/depthImage:o")),
               30, what="recorder connected")
    assert node.rpc_client("/cam2/rpc").call("resume") == "ok resumed"
    out, err = recorder.communicate(timeout=60)
    assert recorder.returncode == 0, err
    log = [json.loads(line) for line in (rec_dir / "cam2__rgbImage:o" / "data.log").read_text().splitlines()]
    assert len(log) == 6, out
    dlog = [json.loads(line) for line in (rec_dir / "cam2__depthImage:o" / "data.log").read_text().splitlines()]
    assert [e["seq"] for e in dlog] == [e["seq"] for e in log]  # rgb and depth share seq
    # play back and compare with the source frames
    with Node("reader", bus) as reader_node:
        rgb_in = reader_node.in_port("/t/rgb:i", Image, strict=True, connect=["/cam2/rgbImage:o"])
        depth_in = reader_node.in_port("/t/depth:i", Image, strict=True, connect=["/cam2/depthImage:o"])
        procs.stop_all()  # the live camera stops; the player takes over its port names
        t0 = time.monotonic()
        assert play(node, rec_dir, rate=1.0, wait_readers=5.0) == 12
        elapsed = time.monotonic() - t0
        got = [rgb_in.read(timeout=5) for _ in range(6)]
        dgot = [depth_in.read(timeout=5) for _ in range(6)]
    import cv2

    for i, (m, d, e) in enumerate(zip(got, dgot, log)):
        assert m is not None and d is not None
        assert (m.seq, m.stamp) == (e["seq"], e["stamp"])
        src = cv2.imread(str(frames / f"{i:03d}.png"))[:, :, ::-1]
        np.testing.assert_array_equal(m.data, src)
        np.testing.assert_array_equal(d.data, np.load(frames / f"{i:03d}.depth.npy"))
    # original timing: 6 frames at 20 Hz span ~0.25 s
    span = log[-1]["t"] - log[0]["t"]
    assert span > 0.15 and elapsed >= span * 0.9
