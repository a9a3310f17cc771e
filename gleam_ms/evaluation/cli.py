"""The command line of ``python -m gleam_ms.evaluate``: flags -> :class:`EvalSettings`, then a run or ``--compare``.

``python -m gleam_ms.evaluate`` is the one evaluation entry point; ``examples/evaluate.py`` and
``python -m gleam_ms.evaluation.cli`` are aliases that call this :func:`main`."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.cli_common import (add_budget, add_device, add_overrides, add_torch_threads, configure_logging,
                                 overrides)
from gleam_ms.core.config import CHOICES, ExploreConfig
from gleam_ms.evaluation.result_files import write_text_atomic
from gleam_ms.evaluation.runner import evaluate
from gleam_ms.evaluation.settings import NOISE_FLAG_FIELDS, EvalSettings
from gleam_ms.evaluation.tables import compare_table
from gleam_ms.core.presets import PROTOCOLS
from gleam_ms.ray_cluster import INSTALL_HINT, ray_installed

log = logging.getLogger(__name__)

DESCRIPTION = ("The benchmark evaluation: fixed shared start poses, "
               "per-episode metrics, result files, the paper's tables.")
"""The ``--help`` summary (the first line of ``gleam_ms.evaluate``'s docstring)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m gleam_ms.evaluate", description=DESCRIPTION,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d = EvalSettings()
    p.add_argument("--policy", default=None, help="random, vacuum, fbe; ans, occant, upen, anm (shipped weights) or NAME:PATH; gleam (the shipped "
                        "GLEAM checkpoint, gleam_ms.checkpoints); or the path of an SB3 .zip (required)")
    p.add_argument("--scenes", default=d.scenes, help="scene spec (gleam_ms.scene_builders.catalog)")
    p.add_argument("--episodes-per-scene", type=int, default=d.episodes_per_scene)
    p.add_argument("--protocol", choices=PROTOCOLS, default=d.protocol_preset,
                   help="preset of every protocol choice (coverage target, counting, termination, noise model; "
                        "docs/evaluation.md); the flags below and --set override it")
    add_budget(p, d.budget, "keyframes per episode, as the protocol counts them (gleam-ms: moves after a free start; "
                            "paper, reference: including the start keyframe)")
    p.add_argument("--max-scenes", type=int, default=None, help="keep only the first N scenes of the spec")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out, help="result folder")
    p.add_argument("--num-envs", type=int, default=d.num_envs, help="parallel envs (CPU: 1)")
    p.add_argument("--workers", type=int, default=d.workers,
                   help="worker processes, each with its own env taking whole scenes (Ray, the 'ray' extra, when > 1)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="run the workers on this Ray cluster (e.g. auto or HOST:PORT); default: a local, "
                        "loopback-only Ray instance")
    add_device(p, d.device)
    add_torch_threads(p, None, help="torch threads of this process (default: torch's own; Ray workers keep one "
                                    "each); not a protocol setting: episodes are the same for every value")
    p.add_argument("--starts", default=None, help="reuse the start poses of this starts.json")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in OUT/episodes.csv")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="an SB3 --policy zip without a policy card is yours: load it with SB3 (which can run code "
                        "stored in the file) without the warning")
    p.add_argument("--force", action="store_true",
                   help="write into an OUT that another tool or configuration wrote (its files are renamed *.bak)")
    p.add_argument("--pose-noise", type=float, default=None, metavar="STD",
                   help="pose noise standard deviation, metres (pose_noise_std_m; default 0; the paper's table labels "
                        "its values sigma^2 yet gives metres: see docs/evaluation.md)")
    p.add_argument("--pose-noise-mode", choices=CHOICES["pose_noise_mode"], default=None,
                   help=f"pose_noise_mode (default {ExploreConfig().pose_noise_mode})")
    p.add_argument("--pose-noise-model", choices=CHOICES["pose_noise_model"], default=None,
                   help="observation: the policy's map is fused from noisy depth at a drifting believed pose and "
                        "coverage scores what the true cameras saw; belief-drift: the same map, and coverage scored "
                        "from it; actuation: the drone arrives off its goal and knows where it is (default: the "
                        "protocol's: observation for paper, belief-drift otherwise)")
    p.add_argument("--depth-noise", type=float, default=None, metavar="STD",
                   help="depth noise standard deviation, metres (depth_noise_std_m; default 0)")
    p.add_argument("--stagnation", action=argparse.BooleanOptionalAction, default=None,
                   help="end episodes after 10 keyframes with < 1 point of coverage gain (default: the protocol's: "
                        "on for paper, off for gleam-ms and reference)")
    p.add_argument("--stagnation-keyframes", type=int, default=None, metavar="N",
                   help="keyframes of the stagnation window (stagnation_keyframes; turns the rule on)")
    p.add_argument("--control-mode", choices=("goal_se2", "goal_cell"), default=None,
                   help=f"the task's action space (default: the one an SB3 .zip was trained for, else "
                        f"{d.control_mode})")
    add_overrides(p, help="extra ExploreConfig override (JSON value), repeatable, e.g. --set camera_height=32")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stochastic", action="store_true",
                   help="trained policies sample actions from their distribution (default: the mean action)")
    p.add_argument("--goal-mask", action="store_true",
                   help="a GLEAM (SB3 goal_cell) policy chooses only among goals it can reach safely "
                        "(gleam_ms.policies.goal_mask)")
    p.add_argument("--fail-fast", action="store_true",
                   help="stop at the first episode that raises (default: report it, leave it out, go on)")
    p.add_argument("--compare", nargs="+", metavar="DIR", default=None,
                   help="print the combined table of these result folders and exit")
    p.add_argument("--table-out", default=None, help="with --compare: also write the table to this file")
    return p


def control_mode_for(policy: str, default: str = EvalSettings.control_mode) -> str:
    """The control mode an SB3 checkpoint acts in (Discrete -> goal_cell, Box -> goal_se2); ``default``
    for the built-in baselines (they act in either) and for paths that are not readable SB3 zips (the
    runner reports those with its own clear error)."""
    from gleam_ms.policies import sb3_path

    policy = sb3_path(policy)
    if not policy.endswith(".zip") or not Path(policy).is_file():
        return default
    import gymnasium as gym
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(policy, device="cpu", load_data=True)
    except Exception:  # noqa: BLE001 - reported by the runner when it loads the policy
        return default
    space = (data or {}).get("action_space")
    return "goal_cell" if isinstance(space, gym.spaces.Discrete) else default


def flag_config(args: argparse.Namespace) -> dict:
    """The ExploreConfig overrides of ``--set`` and of the noise and stagnation flags (a field given both ways, or
    ``--no-stagnation`` with ``--stagnation-keyframes``, raises)."""
    from gleam_ms.core.presets import protocol_env_values

    config = overrides(args.set)
    given = {field_name: getattr(args, dest) for dest, field_name in NOISE_FLAG_FIELDS.items()
             if getattr(args, dest) is not None}
    if args.stagnation_keyframes is not None and args.stagnation_keyframes < 1:
        raise ValueError(f"--stagnation-keyframes must be >= 1, got {args.stagnation_keyframes}; --no-stagnation "
                         "turns the rule off")
    if args.stagnation is False and args.stagnation_keyframes is not None:
        raise ValueError("--no-stagnation and --stagnation-keyframes contradict each other; give one")
    if args.stagnation is False:
        given["stagnation_keyframes"] = None
    elif args.stagnation or args.stagnation_keyframes is not None:
        given["stagnation_keyframes"] = (args.stagnation_keyframes
                                         or protocol_env_values(args.protocol)["stagnation_keyframes"] or 10)
    twice = sorted(set(config) & set(given))
    if twice:
        raise ValueError(f"--set {twice[0]} is also given by its own flag; give it once")
    return {**config, **given}


def settings_from_args(args: argparse.Namespace) -> EvalSettings:
    """The :class:`EvalSettings` of parsed flags (``--set`` values and the noise and stagnation flags as
    ExploreConfig overrides)."""
    return EvalSettings(policy=args.policy, scenes=args.scenes, episodes_per_scene=args.episodes_per_scene,
                        budget=args.budget, max_scenes=args.max_scenes, seed=args.seed, out=args.out,
                        num_envs=args.num_envs, starts=args.starts, resume=args.resume,
                        protocol_preset=args.protocol,
                        control_mode=args.control_mode or control_mode_for(args.policy), device=args.device,
                        config=flag_config(args), progress=not args.no_progress,
                        skip_failed_episodes=not args.fail_fast, stochastic=args.stochastic, goal_mask=args.goal_mask,
                        workers=args.workers, ray_address=args.ray_address, force=args.force,
                        trust_checkpoint=args.trust_checkpoint)


def main(argv: Optional[Sequence[str]] = None) -> int:
    from gleam_ms.cli_errors import add_debug_flag

    configure_logging()
    args = add_debug_flag(build_parser()).parse_args(argv)
    if args.compare:
        table = compare_table(args.compare)
        print(table)
        if args.table_out:
            Path(args.table_out).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(args.table_out, table)
        return 0
    if args.policy is None:
        build_parser().error("--policy is required (random, vacuum, fbe or an SB3 .zip), unless --compare is given")
    if (args.workers > 1 or args.ray_address) and not ray_installed():
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    settings = settings_from_args(args)
    if args.torch_threads is not None:
        import torch

        torch.set_num_threads(args.torch_threads)
    try:
        summary = evaluate(settings)
    except KeyboardInterrupt:
        from gleam_ms.evaluation.result_files import read_episodes

        saved = len(read_episodes(Path(settings.out) / "episodes.csv"))
        log.warning("interrupted: %d episodes are saved in %s; run the same command with --resume to go on from "
                    "there", saved, settings.out)
        return 130
    print((Path(settings.out) / "table.md").read_text())
    if summary.get("failed_scenes"):
        log.warning("incomplete: %d scenes failed to load and their episodes are missing: %s",
                    len(summary["failed_scenes"]), summary["failed_scenes"])
    if summary.get("failed_episodes"):
        log.warning("incomplete: %d episodes raised and are missing: %s; --resume retries them",
                    len(summary["failed_episodes"]), summary["failed_episodes"])
    return 0 if summary.get("complete") else 1


if __name__ == "__main__":  # an alias of ``python -m gleam_ms.evaluate``
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
