"""``r1det demo``: the main demo, headless: the simulated R1 learns the objects of one test group.

Starts ``ports/demo.toml`` (a local router if none runs, the simulator, the blob extractor, the gaze, the
on-line detector and the manager) as separate processes, then tells the story over the manager's RPC
port, as a teacher would speak to the robot:

1. for each object of the group, the teacher shows it in hand (mixed motion) and says "have a look at
   this <object>"; the robot tracks the closest blob, collects frames with the blob's box (the automatic
   supervision, compared here with the simulator's ground truth) and learns the object;
2. each object is shown again in another motion (3D rotation, another seed) and the teacher asks
   "what is this";
3. the group's objects stand on the table and the teacher says "explore the table": the robot explores it
   and refines its model with weak supervision, asking the simulated teacher only about the frames neither
   the detector nor the annotation tracker is sure of (:mod:`r1det.demo_refine`); the mAP on the table's
   views before and after is printed and drawn.

It prints the dialogue, the seconds each object took to learn and the answers. The detector keeps its
models under ``<data dir>/demo`` (``$R1DET_DATA`` or the XDG data dir), so the demo never touches the
models of your own runs; it starts by forgetting what an earlier demo taught. ``--keep`` leaves the
application running afterwards (Ctrl-C stops it): type sentences in ``r1det rpc /manager/rpc`` and watch
``r1det read /detection/dets:o``.

``--annotate``: a person answers the refinement's asks on the web annotation page instead of the simulated
teacher (:func:`with_annotator`; the launcher prints the page's URL with its token, ``[annotator] annotator:
open http://...``), and the refinement waits longer for the answers.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time

import numpy as np

from r1det.boxes import pair_iou
from r1det.bus import Detections, GroundTruth, SeqJoin
from r1det.bus.config import data_home, load_bus_config
from r1det.demo_refine import refinement_story, rpc_status, say
from r1det.launcher import Launcher, Manifest, ModuleSpec, load_manifest

#: the tracker's ports the human side is wired to (ports/demo.toml: to the teacher)
_ASK, _REPLY = "/AnnotationsPropagator/ask:o", "/AnnotationsPropagator/reply:i"
_WITHDRAW = "/AnnotationsPropagator/withdraw:o"  # asks the tracker no longer wants, off the page
#: what the page gets besides the asks: the head camera, the detections (and the class list), the robot's
#: words, and the annotation sentences the manager understood ("let me select one object", ...)
_VIEWER = (("/r1sim/head/rgbImage:o", "/annotator/view:i"), ("/detection/dets:o", "/annotator/dets:i"),
           ("/manager/speak:o", "/annotator/speak:i"), ("/manager/annotate:o", "/annotator/cmd:i"))


def with_annotator(manifest: Manifest, timeout: float = 120.0) -> Manifest:
    """``manifest`` with the web annotator (``/annotator/...``) where the simulated teacher was: the tracker's
    asks go to the page, the page's answers to the tracker, the teacher's ground truth nowhere; the page also
    gets the head camera, the detections, what the robot says and the spoken annotation commands, and the
    asks the tracker withdraws; its viewer asks the manager, the selector and the tracker of ``manifest`` for
    the robot's state and their counts. A request unanswered in ``timeout`` seconds is dropped, the tracker
    interrupted (the exploration goes on) and the manager told (it says so)."""
    teacher = [m for m in manifest.modules if m.kind == "teacher"]
    if not teacher:
        raise ValueError(f"manifest {manifest.name}: no teacher module to replace")
    names = {m.name for m in teacher}

    def rpc_of(kind: str) -> str:
        return next((m.rpc_port for m in manifest.modules if m.kind == kind), "")
    annotator = ModuleSpec("annotator", "annotator", {
        "timeout": timeout, "interrupt_rpc": rpc_of("tracker"), "manager_rpc": rpc_of("manager"),
        "selector_rpc": rpc_of("selector"), "tracker_rpc": rpc_of("tracker")})
    modules = tuple(m for m in manifest.modules if m.kind != "teacher") + (annotator,)

    def of_teacher(port: str) -> bool:
        return any(port.startswith(f"/{n}/") for n in names)
    kept = tuple(c for c in manifest.connections if not (of_teacher(c[0]) or of_teacher(c[1])))
    added = ((_ASK, "/annotator/ask:i"), ("/annotator/reply:o", _REPLY), (_WITHDRAW, "/annotator/withdraw:i"),
             ("/annotator/cmd:o", "/manager/refine:i")) + _VIEWER
    return Manifest(f"{manifest.name}+annotator", modules, kept + added, manifest.path)


class BlobQuality:
    """While active, pairs each blob box with the ground-truth box of the shown object (by frame seq) and
    keeps the IoU of each pair. The pairing is a :class:`~r1det.bus.SeqJoin`, so a box whose partner never
    comes is forgotten after ``capacity`` frames instead of kept for the whole run."""

    def __init__(self, node, capacity: int = 150) -> None:
        self.rois = node.in_port("/demo/roi:i", Detections, strict=True, connect=["/blobExtractor/roi:o"])
        self.gts = node.in_port("/demo/gt:i", GroundTruth, strict=True, connect=["/r1sim/gt:o"])
        self.obj = ""
        self.join = SeqJoin(("truth", "blob"), capacity)  # 150 frames: 5 s of blob latency at 30 frames/s
        self._ious: list[float] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def watch(self, obj: str) -> None:
        """Pair the boxes of ``obj`` from now on (``""``: none), forgetting earlier ones."""
        with self._lock:
            self.obj, self._ious = obj, []
            self.join.clear()

    def ious(self) -> list[float]:
        """IoU of each blob box with the true box of its frame, since :meth:`watch`."""
        with self._lock:
            return list(self._ious)

    def _run(self) -> None:
        while not self._stop.is_set():
            g = self.gts.read(timeout=0.05)
            with self._lock:  # a whole step, so that watch() never mixes two objects' boxes
                pairs = []
                if g is not None and g.camera == "head" and self.obj and self.obj in g.labels:
                    pairs.append(self.join.put("truth", g.image_seq, g.boxes[g.labels.index(self.obj)]))
                while (r := self.rois.read(timeout=0)) is not None:
                    if self.obj:
                        pairs.append(self.join.put("blob", r.image_seq, r.boxes[0]))
                self._ious += [pair_iou(b, t) for t, b in filter(None, pairs)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


def run(group: int, keep: bool, manifest: str, learn_timeout: float, refine: bool = True,
        annotate: bool = False) -> int:
    app = load_manifest(manifest)
    launcher = Launcher(with_annotator(app, timeout=learn_timeout) if annotate else app, load_bus_config())
    quality = None
    try:
        launcher.start()
        node = launcher.node
        assert node is not None  # start() joined the bus
        sim = node.rpc_client("/sim/rpc", timeout=30)
        manager = node.rpc_client("/manager/rpc", timeout=30)
        detector = node.rpc_client("/detection/rpc", timeout=30)
        objects = [line.split()[0] for line in sim.call("objects").splitlines()[1:]
                   if line.split()[2:] == ["test", str(group)]]
        if not objects:
            print(f"error: test group {group} has no objects", file=sys.stderr)
            return 1
        spoken = {o: o.replace("_", " ") for o in objects}
        quality = BlobQuality(node)
        print(f"\nDemo: the teacher shows the {len(objects)} objects of test group {group} "
              f"({', '.join(spoken.values())}) and the robot learns them.\n")
        say(manager, "forget all objects")
        learned: dict[str, float] = {}
        all_ious: list[float] = []
        for k, obj in enumerate(objects):
            print(f"\n[teach] the teacher holds the {spoken[obj]} (mixed motion)")
            sim.call(f"scene handheld {obj} mixed {k}")
            time.sleep(0.5)  # the head turns towards the object
            quality.watch(obj)
            t0 = time.monotonic()
            if not say(manager, f"have a look at this {spoken[obj]}").startswith("ok"):
                continue
            while rpc_status(manager).get("state") != "inference" and time.monotonic() - t0 < learn_timeout:
                time.sleep(0.2)
            took = time.monotonic() - t0
            last = rpc_status(manager).get("last_reply") or ""
            print(f"  Robot:   {last.removeprefix('ok ').removeprefix('fail ')}")
            record = next((r for r in reversed(rpc_status(detector).get("learned", [])) if r["label"] == obj), None)
            ious = quality.ious()
            quality.watch("")
            all_ious += ious
            good = sum(i >= 0.7 for i in ious)
            if record is not None and last.startswith("ok"):
                learned[obj] = took
                print(f"  ({took:.1f} s: {record['collect_s']:.1f} s collecting {record['frames']} frames with the "
                      f"blob's box while extracting their features, then {record['train_s']:.1f} s to finish and "
                      f"train; the blob box matched the true box, IoU >= 0.7, in {good}/{len(ious)} frames)")
            else:
                print(f"  (not learned after {took:.1f} s; detector: {rpc_status(detector).get('last_error')})")
        answers = {}
        print("\n[test] each object is shown again, in a motion not used for teaching (3D rotation)")
        for k, obj in enumerate(objects):
            sim.call(f"scene handheld {obj} rotation3d {100 + k}")
            time.sleep(2.0)  # fresh detections of the new view
            print(f"\n  (the teacher holds the {spoken[obj]})")
            reply = say(manager, "what is this")
            answers[obj] = reply == f"ok It is the {spoken[obj]}"
        print("\nSummary")
        for obj in objects:
            t = f"learned in {learned[obj]:.1f} s" if obj in learned else "not learned"
            print(f"  {spoken[obj]:<12} {t:<18} 'what is this': {'right' if answers.get(obj) else 'wrong'}")
        print(f"  {len(learned)}/{len(objects)} objects learned, {sum(answers.values())}/{len(objects)} named right.")
        if all_ious:
            frac = float(np.mean(np.asarray(all_ious) >= 0.7))
            print(f"  automatic boxes: {len(all_ious)} blob boxes, mean IoU {np.mean(all_ious):.2f} with the true "
                  f"box, IoU >= 0.7 on {100 * frac:.0f}% of them.")
        scores = None
        if refine and learned:
            figure = data_home() / "refinement_map.png"  # the demo's data dir (see main)
            if annotate:
                print("\n[annotate] open the annotation page (the URL above, '[annotator] annotator: open ...') "
                      "and answer the robot's questions there")
            scores = refinement_story(node, group, timeout=learn_timeout * (10 if annotate else 3), figure=figure,
                                      human="annotator" if annotate else "teacher")
        if keep:
            print("\nThe application keeps running; Ctrl-C stops it. Try: r1det rpc /manager/rpc "
                  "(then 'what is this', 'forget the ...', 'have a look at this ...'), "
                  "r1det read /detection/dets:o, r1det rpc /sim/rpc (then 'scene handheld <object>').")
            quality.close()
            quality = None
            launcher.watch()
        return 0 if len(learned) == len(objects) and (scores is not None or not refine) else 1
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    finally:
        if quality is not None:
            quality.close()
        launcher.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--group", type=int, default=0, help="test group whose objects are taught (0-4)")
    p.add_argument("--keep", action="store_true", help="leave the application running afterwards")
    p.add_argument("--manifest", default="demo", help="application manifest (default: the shipped demo)")
    p.add_argument("--learn-timeout", type=float, default=120.0, help="seconds allowed to learn one object")
    p.add_argument("--no-refinement", action="store_true", help="stop after the supervised phase")
    p.add_argument("--annotate", action="store_true",
                   help="answer the refinement's questions yourself on the web annotation page (URL printed)")
    args = p.parse_args(argv)
    os.environ["R1DET_DATA"] = str(data_home() / "demo")  # the modules inherit it
    return run(args.group, args.keep, args.manifest, args.learn_timeout, refine=not args.no_refinement,
               annotate=args.annotate)
