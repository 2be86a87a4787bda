"""The camera module feeds real images from a video file (and pauses/resumes on RPC)."""
import cv2
import numpy as np

from r1det.bus import Image
from tests.helpers import drain


def test_camera_plays_a_video_file(procs, node, tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (160, 120))
    for i in range(8):
        frame = np.zeros((120, 160, 3), np.uint8)
        frame[:, 20 * i:20 * i + 20] = (0, 0, 255)  # a red stripe moving right (BGR)
        writer.write(frame)
    writer.release()
    procs.module("camera", f"source={video}", "rate=30", "prefix=/vid", node=node)
    rgb = node.in_port("/t/rgb:i", Image, strict=True, connect=["/vid/rgbImage:o"])
    msgs = [rgb.read(timeout=10) for _ in range(8)]
    assert all(m is not None and m.data.shape == (120, 160, 3) for m in msgs)
    seqs = [m.seq for m in msgs]
    assert seqs == list(range(seqs[0], seqs[0] + 8))
    # the stripe is red in RGB order and sits where the frame index puts it
    for m in msgs:
        i = m.seq % 8
        col = m.data[:, 20 * i + 10].astype(int).mean(axis=0)
        assert col[0] > 150 and col[2] < 80, (m.seq, col)
    client = node.rpc_client("/camera/rpc")
    assert client.call("pause") == "ok paused"
    drain(rgb, quiet=0.3, what="frames after pause")
    assert rgb.read(timeout=0.5) is None
    assert client.call("resume") == "ok resumed"
    assert rgb.read(timeout=5) is not None
    assert client.call("set rate 60") == "ok rate = 60.0" and client.ask("get rate") == 60.0
    assert client.call("set rate 0").startswith("fail rate: rate must be positive")
    assert client.call("set source x").startswith("fail parameter 'source' cannot change at run time")
