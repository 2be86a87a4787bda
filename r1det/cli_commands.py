"""The commands ``r1det`` hands on to a ``main(argv)`` of their own (benchmarks, simulator tools, the demo,
pre-training), and the command groups: a table of names that imports none of them, so ``--help`` stays fast."""
from __future__ import annotations

from typing import NamedTuple


class Delegated(NamedTuple):
    """A command implemented elsewhere by ``main(argv) -> int``, imported only when it runs."""

    target: str  # "package.module:function"
    help: str    # one line for the ``--help`` of the command group


# Commands implemented elsewhere with their own parser (their ``--help`` is theirs).
DELEGATED: dict[tuple[str, ...], Delegated] = {
    ("sim", "catalog"): Delegated("r1det.sim.commands:catalog_main", "list the procedural object catalog"),
    ("sim", "snapshot"): Delegated("r1det.sim.commands:snapshot_main", "render one annotated picture of a scene"),
    ("sim", "shift"): Delegated("r1det.sim.commands:shift_main",
                                "a picture of one table scene with each factor of its domain shift alone"),
    ("bench", "sim"): Delegated("r1det.bench.sim:main", "simulator frames per second (RGB + depth + ground truth)"),
    ("bench", "bus"): Delegated("r1det.bench.bus:main", "r1det ports against raw Zenoh: throughput, latency, RPC"),
    ("bench", "blobber"): Delegated("r1det.bench.blobber:main", "the in-hand box extractor against ground truth"),
    ("bench", "detector"): Delegated("r1det.bench.detector:main",
                                     "on-line detector mAP and speed against a fine-tuned Faster R-CNN"),
    ("bench", "ablation"): Delegated("r1det.bench.detector_ablation:main",
                                     "on-line detector mAP as its speed settings vary"),
    ("bench", "precision"): Delegated("r1det.bench.precision:main",
                                      "fc6/fc7 and the kernel product in float32, int8, bfloat16: time a frame"),
    ("bench", "falkon"): Delegated("r1det.bench.falkon:main", "time to add one class and to score one image"),
    ("bench", "exploration"): Delegated("r1det.bench.exploration:main",
                                        "what the head camera sees at each step of the explorer's trajectory"),
    ("bench", "naming"): Delegated("r1det.bench.naming:main",
                                   '"what is this" on the test objects taught from blob boxes'),
    ("bench", "tracker"): Delegated("r1det.bench.tracker:main",
                                    "every OpenCV tracker as the annotation tracker on table-top sequences"),
    ("bench", "journal"): Delegated("r1det.bench.journal:main",
                                    "what journalling an annotation costs (write + fsync per annotation)"),
    ("bench", "soak"): Delegated("r1det.bench.soak:main",
                                 "the whole application streaming for minutes: memory, frames/s, latency"),
    ("bench", "selector"): Delegated("r1det.bench.selector:main",
                                     "the detector's table-top score distribution, for the selector's thresholds"),
    ("bench", "refinement"): Delegated("r1det.bench.refinement_cli:main",
                                       "the paper's experiment: Tables I-III on the simulated table, with baselines"),
    ("bench", "shift"): Delegated("r1det.bench.shift:main",
                                  "before-refinement table-top mAP with each factor of the table's shift off"),
    ("pretrain",): Delegated("r1det.detection.pretrain.train:main",
                             "train the off-line stage on simulated frames and ship its weights"),
    ("record",): Delegated("r1det.tools.recorder:record_main", "record output ports into a folder"),
    ("play",): Delegated("r1det.tools.recorder:play_main", "play a recording back on its ports"),
    ("demo",): Delegated("r1det.demo:main", "the main demo, headless: the simulated R1 learns one test group"),
}

#: what each command group is about (the groups are the first words of the two-word DELEGATED commands)
GROUPS: dict[str, str] = {
    "bench": "benchmarks (each prints a table and writes JSON)",
    "sim": "simulator tools",
}
