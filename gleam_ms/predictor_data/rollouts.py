"""Supervision for the occupancy predictors from rollouts on procedural *training* houses.

An episode resets the task in a training house (random start), flies a cheap policy (FBE or Random, small
cameras) and, at a few keyframes, records

* ``inputs``  (2, S, S) uint8: :func:`~gleam_ms.predictors.egocentric_input.local_map_input` of the agent's map;
* ``target``  (S, S) uint8: the ground-truth occupancy at flight height (``SceneGroundTruth.occupancy``: geometry
  in the drone's height band) in the same crop;
* ``valid``   (S, S) bool: cells inside the building (:func:`building_footprint`); the loss ignores the others.

Episodes are grouped into shards ``shard_00000.npz`` ... written atomically, so an interrupted generation resumes
at the first missing shard. Episode ``k`` is reset with seed ``seed + k``: the same command rewrites the same data.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import numpy as np
import torch
from scipy import ndimage
from tqdm import tqdm

from gleam_ms.core.atomic import atomic_path
from gleam_ms.predictors.egocentric_input import crop_grid, crop_window, local_map_input

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

__all__ = ["RolloutDataConfig", "building_footprint", "scene_targets", "target_crop", "generate_shards",
           "load_shards", "check_training_scenes"]


@dataclass(frozen=True)
class RolloutDataConfig:
    """What :func:`generate_shards` records."""

    scenes: str = "procthor:train:3"
    """Scene spec (``procthor...:train`` only: the test split is for evaluation)."""
    episodes: int = 200
    episodes_per_shard: int = 10
    keyframes: tuple = (0, 1, 2, 4, 7)
    """Keyframes recorded in each episode (0 = the start observation); the episode runs to the last one."""
    crop_size: int = 64
    camera_size: int = 64
    seed: int = 0


def check_training_scenes(spec: str) -> None:
    """One clear error unless every part of the scene spec is a ProcTHOR training split."""
    for part in str(spec).split(","):
        pieces = part.strip().split(":")
        if not (pieces[0].startswith("procthor") and len(pieces) >= 2 and pieces[1] == "train"):
            raise ValueError(f"predictor data must come from ProcTHOR training houses ('procthor...:train[:N]'), "
                             f"got {part.strip()!r}: the test split is kept for evaluation")


def building_footprint(occupancy: np.ndarray, navigable: np.ndarray) -> np.ndarray:
    """(H, W) bool cells inside the building: obstacles and free space enclosed by them around the navigable space.

    The free cells next to the navigable ones, with the obstacles, are filled (``binary_fill_holes``); what stays
    connected to the grid border is outside the building (never seen, never a coverage target).
    """
    near = ndimage.binary_dilation(navigable, iterations=1) & ~occupancy
    return ndimage.binary_fill_holes(occupancy | near)


def scene_targets(env: "GleamExploreEnv") -> tuple[torch.Tensor, torch.Tensor]:
    """(B, H, W) uint8 ground-truth occupancy and (B, H, W) bool valid cells of the envs' current scenes.

    Privileged: read from each env's :class:`~gleam_ms.core.scene.SceneGroundTruth` (the task's own per-env ground
    truth); cells of the batch padding are invalid.
    """
    h, w = env.gt.shape
    b = env.num_envs
    occupancy = np.zeros((b, h, w), np.uint8)
    valid = np.zeros((b, h, w), bool)
    for e, gt in enumerate(env.scene_ground_truths()):
        gh, gw = gt.shape
        occupancy[e, :gh, :gw] = gt.occupancy
        valid[e, :gh, :gw] = building_footprint(gt.occupancy, gt.navigable)
    return torch.as_tensor(occupancy, device=env.device), torch.as_tensor(valid, device=env.device)


def target_crop(env: "GleamExploreEnv", size: int, targets: Optional[tuple] = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, S, S) uint8 ground-truth occupancy and (B, S, S) bool valid cells in the crop of ``local_map_input``."""
    occupancy, valid = targets if targets is not None else scene_targets(env)
    top_left = crop_window(env.policy_view(), size)
    return crop_grid(occupancy, top_left, size, fill=0), crop_grid(valid, top_left, size, fill=False)


def _episode(env: "GleamExploreEnv", policy: Any, seed: int, cfg: RolloutDataConfig) -> list[tuple[np.ndarray, ...]]:
    """The (inputs, target, valid) samples of one episode."""
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    policy.reset(base, seed=seed)
    targets = scene_targets(base)
    samples = []
    for keyframe in range(max(cfg.keyframes) + 1):
        if keyframe in cfg.keyframes:
            target, valid = target_crop(base, cfg.crop_size, targets)
            inputs = local_map_input(base.policy_view(), cfg.crop_size)
            samples.append((inputs[0].to(torch.uint8).cpu().numpy(), target[0].cpu().numpy(), valid[0].cpu().numpy()))
        obs, _, terminated, truncated, _ = env.step(policy.act(obs, base))
        if bool(terminated[0]) or bool(truncated[0]):
            break
    return samples


def _make_env(cfg: RolloutDataConfig) -> Any:
    import gymnasium as gym

    import gleam_ms

    return gym.make(gleam_ms.ENV_ID, scenes=cfg.scenes, render_backend="cpu", obs_mode="state_dict",
                    config=dict(camera_width=cfg.camera_size, camera_height=cfg.camera_size, scene_update_prob=1.0))


def generate_shards(out_dir: str, cfg: RolloutDataConfig, progress: bool = True) -> list[Path]:
    """Write the shards of ``cfg`` into ``out_dir`` (skipping those already there); returns all shard paths.

    Even episodes fly FBE, odd ones Random (both seeded by the episode), for maps seen from near frontiers and
    from anywhere.
    """
    from gleam_ms.policies import FrontierPolicy, RandomPolicy

    check_training_scenes(cfg.scenes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = out / "config.json"
    wanted = json.loads(json.dumps(asdict(cfg)))
    if settings.exists():  # more episodes may be added to a folder, nothing else may change
        held = json.loads(settings.read_text())
        if {k: v for k, v in held.items() if k != "episodes"} != {k: v for k, v in wanted.items() if k != "episodes"}:
            raise ValueError(f"{str(out)!r} holds shards of other settings ({settings}); use another --data folder")
    with atomic_path(settings) as tmp:
        tmp.write_text(json.dumps(asdict(cfg), indent=1))
    n_shards = -(-cfg.episodes // cfg.episodes_per_shard)
    paths = [out / f"shard_{k:05d}.npz" for k in range(n_shards)]
    todo = [k for k, p in enumerate(paths) if not p.exists()]
    env = _make_env(cfg) if todo else None
    bar = tqdm(total=cfg.episodes, initial=(n_shards - len(todo)) * cfg.episodes_per_shard, disable=not progress,
               desc="rollout episodes")
    for k in todo:
        samples = []
        for episode in range(k * cfg.episodes_per_shard, min((k + 1) * cfg.episodes_per_shard, cfg.episodes)):
            policy = FrontierPolicy(seed=episode) if episode % 2 == 0 else RandomPolicy(seed=episode)
            samples += _episode(env, policy, cfg.seed + episode, cfg)
            bar.update(1)
        inputs, target, valid = (np.stack(part) for part in zip(*samples))
        with atomic_path(paths[k]) as tmp:
            np.savez_compressed(tmp, inputs=inputs, target=target, valid=valid)
    bar.close()
    if env is not None:
        env.close()
    return paths


def load_shards(data_dir: str) -> dict[str, np.ndarray]:
    """All samples of a data folder: ``inputs`` (N, 2, S, S) uint8, ``target`` (N, S, S) uint8, ``valid`` (N, S, S)."""
    paths = sorted(Path(data_dir).glob("shard_*.npz"))
    if not paths:
        raise FileNotFoundError(f"no shard_*.npz in {str(data_dir)!r}; generate them with "
                                f"examples/train_predictor.py --generate (docs/baselines.md)")
    parts = [np.load(p) for p in paths]
    return {key: np.concatenate([p[key] for p in parts]) for key in ("inputs", "target", "valid")}
