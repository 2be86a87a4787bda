"""`r1det pretrain`: train the off-line stage (neck + RPN + RoI head) on simulated frames of the
pre-training instances, measure proposal recall on the test instances, and ship the weights.

The entry point only parses the command line; the run is :mod:`r1det.detection.pretrain.run` (caches, train
and ship, evaluate), on :mod:`~r1det.detection.pretrain.config`, :mod:`~r1det.detection.pretrain.frames`,
:mod:`~r1det.detection.pretrain.loop` (with :mod:`~r1det.detection.pretrain.schedule`),
:mod:`~r1det.detection.pretrain.recall` and :mod:`~r1det.detection.pretrain.model_card`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from r1det.detection.offline.backbone import EfficientNetLite0Backbone
from r1det.detection.offline.extractor import WEIGHTS_FILENAME
from r1det.detection.offline.stage import OfflineStageConfig
from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import SimSceneConfig
from r1det.detection.pretrain.frames import split_names
from r1det.detection.pretrain.run import PretrainRun, evaluate_only, train_and_ship


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="r1det pretrain", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("models"), help="folder for weights, metrics and model card")
    p.add_argument("--frames", type=int, default=PretrainConfig.frames, help="training frames")
    p.add_argument("--epochs", type=int, default=PretrainConfig.epochs)
    p.add_argument("--max-batches", type=int, default=PretrainConfig.max_batches,
                   help="training batches, the schedule is annealed over them (0: --epochs full epochs)")
    p.add_argument("--eval-frames", type=int, default=PretrainConfig.eval_frames, help="test frames per scene kind")
    p.add_argument("--batch-size", type=int, default=PretrainConfig.batch_size)
    p.add_argument("--lr", type=float, default=PretrainConfig.lr)
    p.add_argument("--train-minutes", type=float, default=0.0, help="cap on training wall time (0: none)")
    p.add_argument("--data", choices=("sim", "synthetic"), default="sim")
    p.add_argument("--shifted-tables", type=float, default=SimSceneConfig.shifted_tables,
                   help="share of the training table scenes with the table shift on (0: plain tables only)")
    p.add_argument("--table-shift", default=",".join(SimSceneConfig.table_shift),
                   help="comma-separated shift factors of those scenes (r1det.sim.shift; clutter's distractors "
                        "carry no box)")
    p.add_argument("--tune-trunk", choices=("none", "s32", "s16"), default="s16",
                   help="train the trunk's blocks from this level on with the stage (s32: blocks 11-15, s16: 5-15; "
                        "none: the ImageNet trunk stays frozen)")
    p.add_argument("--trunk-lr-factor", type=float, default=PretrainConfig.trunk_lr_factor,
                   help="the tuned blocks' learning rate relative to --lr")
    p.add_argument("--cache-dir", type=Path, default=None, help="keep trunk-feature caches here (reused if present)")
    p.add_argument("--eval-only", action="store_true", help="only measure the proposal recall of --weights")
    p.add_argument("--weights", type=Path, default=None, help="weights to evaluate (default: OUT/offline_stage.pt)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    config = PretrainConfig(seed=args.seed, data=args.data, frames=args.frames, eval_frames=args.eval_frames,
                            epochs=args.epochs, max_batches=args.max_batches, batch_size=args.batch_size, lr=args.lr,
                            trunk_lr_factor=args.trunk_lr_factor,
                            train_minutes=args.train_minutes,
                            scenes=SimSceneConfig(shifted_tables=args.shifted_tables,
                                                  table_shift=tuple(f for f in args.table_shift.split(",") if f)))
    torch.manual_seed(config.seed)
    pre_names, test_names, description = split_names(config)
    tuned = {"none": (), "s32": ("s32",), "s16": ("s16", "s32")}[args.tune_trunk]
    run = PretrainRun(config, OfflineStageConfig(tuned_levels=tuned), EfficientNetLite0Backbone(), pre_names,
                      test_names, description, args.cache_dir)
    if args.eval_only:
        return evaluate_only(run, args.weights or (args.out / WEIGHTS_FILENAME), args.out)
    command = "r1det pretrain " + " ".join(argv if argv is not None else sys.argv[1:])
    return train_and_ship(run, args.out, command)


if __name__ == "__main__":
    raise SystemExit(main())
