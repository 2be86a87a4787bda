"""Who annotated what during a refinement: the annotations sent to the detector, recorded with their frames,
and a PNG contact sheet of some of them with the boxes coloured by source (self-label, tracker, human)."""
from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from r1det.bus import Annotation, Image
from r1det.drawing import caption_bar, draw_labelled_boxes

#: box colour (RGB) of each kind of annotator
SOURCE_COLOURS = {"self": (40, 160, 255), "tracker": (255, 170, 0), "human": (40, 200, 40)}


def source_of(annotator: str) -> str:
    """``self``, ``tracker`` or ``human`` (the teacher, a person on the web page: anyone else)."""
    return annotator if annotator in ("self", "tracker") else "human"


class AnnotationLog:
    """Records the annotations sent to the detector (``connect``: their ports) and the refinement frames they
    are about (``frames``: the detector's ``/detection/refine/image:o``), the last ``capacity`` frames kept."""

    def __init__(self, node, name: str, connect: list[str], frames: str = "/detection/refine/image:o",
                 capacity: int = 600) -> None:
        self._ann = node.in_port(f"{name}/annotations:i", Annotation, strict=True, connect=connect)
        self._img = node.in_port(f"{name}/image:i", Image, strict=True, connect=[frames])
        self._frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self.capacity = capacity
        self.records: list[tuple[Annotation, np.ndarray | None]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"annlog{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            img = self._img.read(timeout=0.05)
            with self._lock:
                if img is not None and img.encoding == "rgb8":
                    self._frames[img.seq] = img.data
                    while len(self._frames) > self.capacity:
                        self._frames.popitem(last=False)
                while (a := self._ann.read(timeout=0)) is not None:
                    frame = a.image.to_array() if a.image is not None else self._frames.get(a.image_seq)
                    self.records.append((a, frame))

    def counts(self) -> dict[str, int]:
        """Annotations recorded per source."""
        with self._lock:
            out = dict.fromkeys(SOURCE_COLOURS, 0)
            for a, _ in self.records:
                out[source_of(a.annotator)] += 1
            return out

    def write_sheet(self, path: Path, per_source: int = 3) -> int:
        """A PNG of up to ``per_source`` annotated frames of each source (spread over the round), each
        with its boxes in the source's colour; the number of frames drawn."""
        import cv2

        with self._lock:
            records = [(a, f) for a, f in self.records if f is not None]
        tiles = []
        for source, colour in SOURCE_COLOURS.items():
            mine = [(a, f) for a, f in records if source_of(a.annotator) == source]
            for i in np.linspace(0, len(mine) - 1, min(per_source, len(mine))).round().astype(int) if mine else []:
                a, frame = mine[i]
                drawn = draw_labelled_boxes(frame, a.boxes, list(a.labels), [colour] * len(a.labels))
                tiles.append(caption_bar(drawn, f"frame {a.image_seq}: {a.annotator}"))
        if not tiles:
            return 0
        h, w = tiles[0].shape[:2]
        tiles = [cv2.resize(t, (w, h)) for t in tiles]
        cols = 3
        rows = [tiles[i:i + cols] + [np.zeros_like(tiles[0])] * (cols - len(tiles[i:i + cols]))
                for i in range(0, len(tiles), cols)]
        sheet = np.concatenate([np.concatenate(r, axis=1) for r in rows], axis=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.png")
        cv2.imwrite(str(tmp), sheet[:, :, ::-1])
        tmp.replace(path)
        return len(tiles)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
