"""``r1det demo``: the main demo, headless.

Starts ``ports/demo.toml`` (a local router if none runs, the simulator, the blob extractor, the gaze
controller) as separate processes, then for each object of one test group: the teacher shows it in hand, and the robot
extracts its bounding box from depth alone; the demo compares every extracted box with the
simulator's ground truth (paired by frame ``seq``) and prints what happens. ``--keep`` leaves the
application running afterwards (Ctrl-C stops it), so you can type ``r1det rpc /sim/rpc`` and watch
``r1det read /blobExtractor/roi:o``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from r1det.bus import Detections, GroundTruth
from r1det.bus.config import load_bus_config
from r1det.eval.voc import box_iou_np
from r1det.launcher import Launcher, load_manifest


def watch_object(node, obj: str, seconds: float) -> tuple[int, int, list[float]]:
    """Frames seen, blobs extracted and the IoU of each blob with the ground truth over ``seconds``."""
    rois = node.in_port(f"/demo/roi/{obj}:i", Detections, strict=True, connect=["/blobExtractor/roi:o"])
    gts = node.in_port(f"/demo/gt/{obj}:i", GroundTruth, strict=True, connect=["/r1sim/gt:o"])
    truth: dict[int, np.ndarray] = {}
    blobs: dict[int, np.ndarray] = {}
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        g = gts.read(timeout=0.05)
        while g is not None:
            if g.camera == "head" and obj in g.labels:
                truth[g.image_seq] = g.boxes[g.labels.index(obj)]
            g = gts.read(timeout=0)
        r = rois.read(timeout=0)
        while r is not None:
            blobs[r.image_seq] = r.boxes[0]
            r = rois.read(timeout=0)
    for port in (rois, gts):
        port.close()
        node.forget(port)
    ious = [float(box_iou_np(blobs[s][None], truth[s][None])[0, 0]) for s in blobs if s in truth]
    return len(truth), len(blobs), ious


def run(group: int, seconds: float, keep: bool, manifest: str) -> int:
    launcher = Launcher(load_manifest(manifest), load_bus_config())
    try:
        launcher.start()
        node = launcher.node
        sim = node.rpc_client("/sim/rpc", timeout=30)
        objects = [line.split()[0] for line in sim.call("objects").splitlines()[1:]
                   if line.split()[2:] == ["test", str(group)]]
        print(f"\nDemo: the teacher shows the {len(objects)} objects of test group {group}; the robot tracks the "
              "closest depth blob with its gaze and takes its box as automatic ground truth.\n")
        print("gaze:", node.rpc_client("/gaze/rpc").call("track-blob"))
        all_ious = []
        for obj in objects:
            print(f'Teacher: "have a look at this {obj.split("_")[0]}" (shows {obj}, mixed motion)')
            reply = sim.call(f"scene handheld {obj} mixed")
            if not reply.startswith("ok"):
                print(f"  sim: {reply}")
                continue
            time.sleep(0.5)  # the head settles on the object
            frames, n_blobs, ious = watch_object(node, obj, seconds)
            all_ious += ious
            good = sum(i >= 0.7 for i in ious)
            mean = f"{np.mean(ious):.2f}" if ious else "-"
            print(f"  Robot: I see a blob in {n_blobs} of {frames} frames; mean IoU with the true box {mean}, "
                  f"IoU >= 0.7 in {good}/{len(ious)}")
        if all_ious:
            frac = float(np.mean(np.asarray(all_ious) >= 0.7))
            print(f"\nOver all objects: {len(all_ious)} boxes, mean IoU {np.mean(all_ious):.3f}, "
                  f"IoU >= 0.7 on {100 * frac:.1f}% of them.")
        status = sim.call("status")
        print("sim status:", status[:200] + ("..." if len(status) > 200 else ""))
        if keep:
            print("\nThe application keeps running; Ctrl-C stops it. Try: r1det rpc /sim/rpc")
            launcher._stop.clear()
            while not launcher._stop.wait(0.5):
                launcher.watch_once()
        return 0
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    finally:
        launcher.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--group", type=int, default=0, help="test group whose objects are shown (0-4)")
    p.add_argument("--seconds", type=float, default=4.0, help="seconds each object is shown")
    p.add_argument("--keep", action="store_true", help="leave the application running afterwards")
    p.add_argument("--manifest", default="demo", help="application manifest (default: the shipped demo)")
    args = p.parse_args(argv)
    return run(args.group, args.seconds, args.keep, args.manifest)
