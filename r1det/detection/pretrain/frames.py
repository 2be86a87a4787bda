"""Which frames a pre-training run sees: the instance split (pre-training vs test instances), the training
frames and the test frames of each scene kind, from the simulator or synthetic shapes."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import LabelledFrame, sim_frames, synthetic_class_names, synthetic_frames


def split_names(config: PretrainConfig) -> tuple[list[str], list[str], dict[str, Any]]:
    """(pre-training instance names, test instance names, description of the data for the model card)."""
    if config.data == "synthetic":
        names = synthetic_class_names()
        return names[:12], names[12:], {"kind": "synthetic shapes on noise"}
    from r1det.sim import Catalog

    cat = Catalog(seed=0)
    return ([o.name for o in cat.pretrain], [o.name for o in cat.test],
            {"kind": "MuJoCo simulator", "catalog_seed": 0, "categories": sorted({o.category for o in cat.pretrain})})


def _simulator(config: PretrainConfig):
    from r1det.sim import SimConfig, Simulator

    return Simulator(SimConfig(width=config.scenes.width, height=config.scenes.height, seed=config.seed,
                               catalog_seed=0))


def training_frames(config: PretrainConfig, names: list[str]) -> Iterator[LabelledFrame]:
    """``config.frames`` frames of the pre-training instances only."""
    if config.data == "synthetic":
        yield from synthetic_frames(config.frames, config.seed, (config.scenes.height, config.scenes.width),
                                    classes=names)
        return
    sim = _simulator(config)
    try:
        n_hand = config.frames // 2
        yield from sim_frames(sim, "handheld", names, n_hand, config.seed, config.scenes)
        yield from sim_frames(sim, "table", names, config.frames - n_hand, config.seed + 1, config.scenes)
    finally:
        sim.close()


#: Scene kinds of the recall table: hand-held, the test groups' plain tables, and their tables with every
#: factor of the table shift on (the scenes the refinement phase explores).
TEST_KINDS: tuple[str, ...] = ("handheld", "table", "table_shifted")


def test_frames(config: PretrainConfig, names: list[str], kind: str) -> Iterator[LabelledFrame]:
    """``config.eval_frames`` frames of the TEST instances (never used to train), for proposal recall.

    kind: one of :data:`TEST_KINDS`.
    """
    if kind not in TEST_KINDS:
        raise ValueError(f"kind must be one of {', '.join(TEST_KINDS)}, got {kind!r}")
    seed = config.seed + 1000
    if config.data == "synthetic":
        for f in synthetic_frames(config.eval_frames, seed + TEST_KINDS.index(kind),
                                  (config.scenes.height, config.scenes.width), classes=names):
            yield dataclasses.replace(f, source=kind)
        return
    sim = _simulator(config)
    try:
        if kind == "handheld":
            yield from sim_frames(sim, "handheld", names, config.eval_frames, seed, config.scenes)
        else:
            from r1det.sim.shift import SHIFT_FACTORS

            groups = [(g, a) for a in ("A", "B") for g in range(5)]
            yield from sim_frames(sim, "table", names, config.eval_frames, seed, config.scenes, groups=groups,
                                  shift=SHIFT_FACTORS if kind == "table_shifted" else ())
    finally:
        sim.close()
