"""Teach the detector from a folder of images and a boxes file, without the robot, then use it.

    python examples/teach_from_folder.py FOLDER [--test FOLDER2] [--out model.pt]

FOLDER holds the images (``.png``/``.jpg``) and ``boxes.csv``, one box per line::

    file,label,x1,y1,x2,y2
    000.png,mug,112,80,180,150

(pixels, 0-based, x2/y2 exclusive; an image may have several lines, one per object). Every label becomes a
class of the on-line detector, trained on the shipped off-line stage's features, as the robot does when a
person shows it an object. With ``--test`` each image of FOLDER2 is detected and printed
(``file label score x1 y1 x2 y2``, the best detection per image; ``-`` when nothing is found).

The model file is what the detector module loads: copy it to ``<data_dir>/models/<name>.pt`` of a running
``r1det module detector`` and send ``load model <name>`` to ``/detector/rpc``.
"""
from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from r1det.detection.offline.extractor import FeatureExtractor
from r1det.detection.online.detector import OnlineDetector

IMAGES = (".png", ".jpg", ".jpeg", ".bmp")


def read_rgb(path: Path) -> np.ndarray:
    """An image file as uint8 [H, W, 3] RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"cannot read image {path}")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def read_boxes(folder: Path) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """``boxes.csv`` of a folder → {label: [(image uint8 [H, W, 3], boxes float32 [G, 4]), ...]}."""
    per_image: dict[tuple[str, str], list[list[float]]] = defaultdict(list)
    with open(folder / "boxes.csv", newline="") as f:
        for row in csv.DictReader(f):
            per_image[(row["label"], row["file"])].append([float(row[k]) for k in ("x1", "y1", "x2", "y2")])
    images: dict[str, np.ndarray] = {}
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for (label, name), boxes in per_image.items():
        image = images.setdefault(name, read_rgb(folder / name))
        out[label].append((image, np.array(boxes, np.float32)))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", type=Path, help="images and boxes.csv")
    p.add_argument("--test", type=Path, help="a folder of images to detect once trained")
    p.add_argument("--out", type=Path, default=Path("detector_model.pt"), help="model file to write")
    args = p.parse_args(argv)

    detector = OnlineDetector(FeatureExtractor.from_weights())  # the shipped off-line stage
    for label, frames in sorted(read_boxes(args.folder).items()):
        report = detector.train(label, frames)
        print(f"learned {label} from {len(frames)} images ({report.n_positives} boxes)", flush=True)
    detector.save_model(args.out)
    print(f"wrote {args.out}: classes {', '.join(detector.classes)}")

    for path in sorted(q for q in (args.test.iterdir() if args.test else ()) if q.suffix.lower() in IMAGES):
        dets = detector.predict(read_rgb(path))  # best first
        if len(dets.labels) == 0:
            print(f"{path.name} -")
            continue
        x1, y1, x2, y2 = (float(v) for v in dets.boxes[0])
        print(f"{path.name} {dets.labels[0]} {float(dets.scores[0]):.3f} {x1:.0f} {y1:.0f} {x2:.0f} {y2:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
