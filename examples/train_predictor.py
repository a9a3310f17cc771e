"""Train the occupancy predictors of the UPEN and OccAnt baselines (supervised, CPU-sized).

    # 1. rollouts on procedural training houses -> shards (resumes at the first missing shard)
    python examples/train_predictor.py --data runs/predictor_data --generate-episodes 200 --epochs 0
    # 2. UPEN's ensemble of 4 (bootstrap samples, one seed each) and OccAnt's single model
    python examples/train_predictor.py --data runs/predictor_data --out checkpoints/upen_ensemble_cpu.pt \
        --members 4 --epochs 12
    python examples/train_predictor.py --data runs/predictor_data --out checkpoints/occant_anticipation_cpu.pt \
        --members 1 --epochs 12

Training saves its progress after every epoch to ``<out>.progress.pt``: the same command resumes from the last
saved epoch. docs/baselines.md gives the commands the shipped weights were trained with.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional

import torch

from gleam_ms.cli_common import add_alias, add_torch_threads
from gleam_ms.cli_errors import add_debug_flag, run_cli
from gleam_ms.predictor_data.rollouts import RolloutDataConfig, generate_shards, load_shards
from gleam_ms.predictors.training import TrainConfig, train_predictors


def parse_args(argv: list[str]) -> argparse.Namespace:
    data, train = RolloutDataConfig(), TrainConfig()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--data", required=True, help="folder of rollout shards (read, and written by --generate-episodes)")
    parser.add_argument("--out", help="predictor file to write (required unless --epochs 0)")
    parser.add_argument("--members", type=int, default=train.members, help="ensemble size (1 = a single model)")
    parser.add_argument("--epochs", type=int, default=train.epochs, help="passes over each member's sample")
    parser.add_argument("--batch-size", type=int, default=train.batch_size)
    parser.add_argument("--learning-rate", dest="lr", type=float, default=train.lr, help="Adam learning rate")
    add_alias(parser, ["--lr"], "lr", type=float)
    parser.add_argument("--seed", type=int, default=train.seed, help="seed of members, bootstrap samples and batches")
    parser.add_argument("--base-channels", type=int, default=train.base_channels, help="UNet width at full resolution")
    parser.add_argument("--levels", type=int, default=train.levels, choices=(2, 3), help="UNet resolutions")
    parser.add_argument("--generate-episodes", type=int, default=0,
                        help="first write (or complete) this many rollout episodes into --data")
    parser.add_argument("--scenes", default=data.scenes, help="training houses of the rollouts (procthor...:train only)")
    parser.add_argument("--keyframes", default=",".join(map(str, data.keyframes)),
                        help="keyframes recorded per episode (0 = the start observation)")
    parser.add_argument("--crop-size", type=int, default=data.crop_size, help="crop edge in map cells")
    parser.add_argument("--camera-size", type=int, default=data.camera_size, help="camera width = height of the rollouts")
    add_torch_threads(parser, 1, help="torch CPU threads")
    parser.add_argument("--evaluate", metavar="SCENES",
                        help="after training (or with --epochs 0, of --out as it is): IoU on unseen cells in these "
                             "houses against trivial predictors (any split: this only measures)")
    parser.add_argument("--evaluate-episodes", type=int, default=8, help="episodes of --evaluate")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm progress bars")
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    if (args.epochs > 0 or args.evaluate) and not args.out:
        parser.error("--out is required to train (--epochs > 0) or to --evaluate")
    if args.members < 1 or args.epochs < 0:
        parser.error("--members must be >= 1 and --epochs >= 0")
    return args


def main(argv: list[str]) -> Optional[int]:
    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    data_cfg = RolloutDataConfig(scenes=args.scenes, episodes=args.generate_episodes,
                                 keyframes=tuple(int(k) for k in args.keyframes.split(",")),
                                 crop_size=args.crop_size, camera_size=args.camera_size, seed=args.seed)
    if args.generate_episodes > 0:
        generate_shards(args.data, data_cfg, progress=not args.no_progress)
    if args.epochs > 0:
        data = load_shards(args.data)
        cfg = TrainConfig(members=args.members, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                          seed=args.seed, base_channels=args.base_channels, levels=args.levels)
        meta = {"data": args.data, "crop_size": int(data["inputs"].shape[-1]), "command": " ".join(sys.argv)}
        train_predictors(data, args.out, cfg, meta=meta, progress=not args.no_progress)
        print(f"wrote {args.out} ({args.members} model(s), {len(data['inputs'])} samples)")
    if args.evaluate:
        print_held_out_table(args.out, args.evaluate, args.evaluate_episodes)
    return None


def print_held_out_table(weights: str, scenes: str, episodes: int) -> None:
    """A markdown table: IoU over unseen cells of ``weights`` and of trivial predictors in ``scenes``."""
    from gleam_ms.predictor_data.held_out import held_out_samples, iou_rows
    from gleam_ms.predictors.occupancy_net import load_predictors

    models = load_predictors(weights)
    data = held_out_samples(scenes, episodes=episodes)
    unseen = int((data["valid"] & (data["inputs"].sum(1) == 0)).sum())
    print(f"\n{scenes}: {len(data['inputs'])} crops, {unseen} unseen valid cells\n")
    print("| predictor | IoU (unseen cells) |\n|---|---|")
    for name, iou in iou_rows({f"{weights} ({len(models)} model(s))": models}, data):
        print(f"| {name} | {iou:.3f} |")


if __name__ == "__main__":
    sys.exit(run_cli(main))
