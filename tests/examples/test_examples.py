"""Each example of examples/ runs as a newcomer would run it: real processes on a real router where it
talks to the bus, its inputs made here (camera frames, simulator renders)."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from r1det.bus import Detections, connect, list_ports, parse_reply
from tests.helpers import make_frames, wait_until

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# runs a script (argv[1:]) and fails if it imported any r1det module
WITHOUT_R1DET = """
import runpy, sys
sys.argv = sys.argv[1:]
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
finally:
    assert not [m for m in sys.modules if m.split(".")[0] == "r1det"], "the example imported r1det"
"""


def test_hello_ports_sends_and_reads_its_own_frames(procs):
    done = subprocess.run([sys.executable, str(EXAMPLES / "hello_ports.py")], env=procs.env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) >= 25, lines  # one per frame read back (frames sent before the connection are not)
    for line in lines:  # "frame 7: red box at x=35..75": the stripe of frame i starts at 5 i
        seq, x = line.split(":")[0].split()[1], line.split("x=")[1].split("..")
        assert [int(v) for v in x] == [5 * int(seq), 5 * int(seq) + 40], line


def test_my_module_counts_labels_and_answers_rpc(procs, node):
    pub = node.out_port("/t/dets:o", Detections)
    proc = procs.spawn([sys.executable, str(EXAMPLES / "my_module.py"), "--set", "source=/t/dets:o",
                        "--set", "period=0.02"])
    # the module serves its RPC port last, once configured (r1det.module): its in-port may listen before
    def ready() -> bool:
        alive = proc.poll() is None and any(p.name == "/counter/rpc" for p in list_ports(node, timeout=0.5))
        return alive and pub.has_readers()
    wait_until(ready, 60, what="the counter's RPC port alive and the counter listening to /t/dets:o")
    for labels in (["mug"], ["mug", "book"], []):
        pub.write(Detections(image_seq=1, boxes=[[1, 2, 30, 40]] * len(labels), scores=[0.9] * len(labels),
                             labels=labels))
    rpc = node.rpc_client("/counter/rpc")
    wait_until(lambda: rpc.call("count") == 'ok {"mug": 2, "book": 1}', 20, what="the counts")
    assert rpc.ask("status")["detections"] == 3
    assert rpc.call("reset") == "ok reset" and rpc.call("count") == "ok {}"
    assert rpc.call("dance").startswith("fail unknown command 'dance'; accepted: help, status, get, quit, count, reset")
    assert rpc.call("quit") == "ok bye"
    assert proc.wait(timeout=10) == 0, proc.log_path.read_text()


def test_my_module_refuses_a_wrong_setting(procs):
    done = subprocess.run([sys.executable, str(EXAMPLES / "my_module.py"), "--set", "nosuch=1"], env=procs.env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "unknown settings ['nosuch']" in done.stderr


def test_plain_zenoh_client_reads_detections_and_calls_rpc(procs, node, tmp_path):
    """Only zenoh and msgpack: the example must not import r1det (checked), yet decodes the blobber's boxes."""
    procs.module("camera", f"source={make_frames(tmp_path / 'frames')}", "rate=30", node=node)
    procs.module("blobber", node=node)
    assert connect(node, "/camera/depthImage:o", "/blobExtractor/depth:i")["ok"]
    done = subprocess.run([sys.executable, "-c", WITHOUT_R1DET, str(EXAMPLES / "plain_zenoh_client.py"),
                           "--connect", procs.endpoint, "--namespace", "test", "--port", "/blobExtractor/roi:o",
                           "--count", "4", "--rpc", "/blobber/rpc", "--call", "status"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 5, lines
    for line in lines[:4]:
        kind, seq, image_seq, n, label, score, *box = line.split()
        assert (kind, n, label) == ("Detections", "1", "blob")
        i = int(image_seq) % 6  # the near rectangle of make_frames moves 5 px per frame
        assert [int(v) for v in box] == [100 + 5 * i, 100, 150 + 5 * i, 140], line
    reply = lines[4]
    assert parse_reply(reply).json()["module"] == "blobber"


def render_folder(folder: Path, names: list[str], motion: str, frames: int, seed: int) -> list[tuple[str, str, list]]:
    """Hand-held simulator frames of each object and a boxes.csv (file,label,x1,y1,x2,y2) beside them."""
    import cv2

    from r1det.sim import Catalog, SimConfig, Simulator

    folder.mkdir()
    rows = []
    with Simulator(SimConfig(width=320, height=240), catalog=Catalog(seed=0)) as sim:
        for name in names:
            sim.scene_handheld(name, motion, seed=seed)
            for k in range(4 * frames):
                if sum(r[1] == name for r in rows) == frames:
                    break
                for _ in range(4):
                    sim.step()
                cam = sim.render(("head",)).cameras["head"]
                gt = [g.box for g in cam.gt if g.label == name]
                if gt:
                    file = f"{name}_{k:03d}.png"
                    cv2.imwrite(str(folder / file), cam.rgb[:, :, ::-1])
                    rows.append((file, name, [round(v) for v in gt[0]]))
    with open(folder / "boxes.csv", "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["file", "label", "x1", "y1", "x2", "y2"])
        out.writerows([file, name, *box] for file, name, box in rows)
    return rows


def iou(a: list[float], b: list[float]) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - w * h
    return w * h / union


def test_teach_from_folder_learns_two_objects_and_finds_them_in_new_frames(tmp_path):
    names = ["mug_10", "book_2"]  # two of the 21 test objects (never seen by the off-line stage)
    render_folder(tmp_path / "train", names, "mixed", 12, seed=0)
    held_out = render_folder(tmp_path / "test", names, "mixed", 4, seed=1)  # another phase of the motion
    model = tmp_path / "model.pt"
    done = subprocess.run([sys.executable, str(EXAMPLES / "teach_from_folder.py"), str(tmp_path / "train"),
                           "--test", str(tmp_path / "test"), "--out", str(model)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"wrote {model}: classes book_2, mug_10" in done.stdout
    assert model.is_file()
    found = {line.split()[0]: line.split()[1:] for line in done.stdout.splitlines()
             if line.endswith(tuple("0123456789-")) and line.split()[0].endswith(".png")}
    assert sorted(found) == sorted(file for file, _, _ in held_out)
    for file, name, box in held_out:
        label, score, *got = found[file]
        assert label == name and iou([float(v) for v in got], box) >= 0.5, (file, found[file], box)
