"""mAP of a running detector against the simulator's ground truth, measured on the bus.

:class:`LiveScore` reads a ``Detections`` port (``/detection/dets:o`` in inference, or
``/detection/refine/predictions:o`` during refinement) and the simulator's ``/r1sim/gt:o``, pairs the two by
frame (``image_seq``) with a :class:`~r1det.bus.SeqJoin`, and gives the Pascal VOC mAP (IoU 0.5) of the
frames it paired between :meth:`LiveScore.start` and :meth:`LiveScore.stop`. It is evaluation, one of the two
readers of ground truth besides the simulated teacher (DESIGN §4); the demo and the end-to-end tests use it
to compare the model before and after a refinement on the same table views.
"""
from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

from r1det.bus import Detections, GroundTruth, SeqJoin
from r1det.eval.voc import evaluate_detections


@dataclass
class LiveResult:
    """What one :meth:`LiveScore.stop` measured.

    Attributes:
        map: VOC mAP (IoU 0.5, 11-point) over the classes with ground truth.
        ap: class -> AP.
        frames: frames paired (detections and ground truth of the same image).
        boxes: true boxes scored.
    """

    map: float
    ap: dict[str, float] = field(default_factory=dict)
    frames: int = 0
    boxes: int = 0


class LiveScore:
    """Pairs detections with ground truth by frame while active (see the module docstring).

    Args:
        node: the bus node that reads.
        name: prefix of this reader's ports (e.g. ``/demo/before``).
        detections: the Detections port read (``/detection/dets:o``).
        truth: the GroundTruth port read.
        camera: the camera whose ground truth counts (the detector's images come from it).
        capacity: frames kept waiting for their partner (ground truth comes at 30 frames/s, detections slower).
    """

    def __init__(self, node, name: str, detections: str = "/detection/dets:o", truth: str = "/r1sim/gt:o",
                 camera: str = "head", capacity: int = 300) -> None:
        self._dets = node.in_port(f"{name}/dets:i", Detections, strict=True, connect=[detections])
        self._gts = node.in_port(f"{name}/gt:i", GroundTruth, strict=True, connect=[truth])
        self.camera = camera
        self._join = SeqJoin(("truth", "dets"), capacity)
        self._pairs: list[tuple[GroundTruth, Detections]] = []
        self._active = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"livescore{name}", daemon=True)
        self._thread.start()

    def start(self) -> None:
        """Pair frames from now on, forgetting earlier ones."""
        with self._lock:
            self._pairs, self._active = [], True
            self._join.clear()

    def stop(self, classes: Sequence[str] | None = None) -> LiveResult:
        """Stop pairing and score what was paired; only ground truth of ``classes`` counts when given
        (the classes the detector was taught), with detections of other labels ignored."""
        with self._lock:
            self._active = False
            pairs = list(self._pairs)
        keep = None if classes is None else set(classes)
        dets, gts = [], []
        for g, d in pairs:
            gi = [i for i, lab in enumerate(g.labels) if keep is None or lab in keep]
            di = [i for i, lab in enumerate(d.labels) if keep is None or lab in keep]
            gts.append((g.boxes[gi].reshape(-1, 4), [g.labels[i] for i in gi]))
            dets.append((d.boxes[di].reshape(-1, 4), d.scores[di], [d.labels[i] for i in di]))
        if not pairs:
            return LiveResult(0.0)
        result = evaluate_detections(dets, gts)
        return LiveResult(result.map, {str(k): float(v) for k, v in result.ap_per_class.items()}, len(pairs),
                          int(sum(len(g[1]) for g in gts)))

    def frames(self) -> int:
        """Frames paired since :meth:`start`."""
        with self._lock:
            return len(self._pairs)

    def _run(self) -> None:
        while not self._stop.is_set():
            g = self._gts.read(timeout=0.05)
            with self._lock:
                matched = []
                if g is not None and g.camera == self.camera and self._active:
                    matched.append(self._join.put("truth", g.image_seq, g))
                while (d := self._dets.read(timeout=0)) is not None:
                    if self._active and d.image_seq >= 0:
                        matched.append(self._join.put("dets", d.image_seq, d))
                self._pairs += [m for m in matched if m is not None]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


def describe(result: LiveResult) -> str:
    """``mAP 0.61 on 212 frames (854 true boxes)``."""
    return f"mAP {result.map:.2f} on {result.frames} frames ({result.boxes} true boxes)"

