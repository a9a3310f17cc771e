"""Batches of episodes on one env: scene builds, start poses, seeds, rollouts, result rows; failures come back as
data, not exceptions.

The in-process loop and every Ray worker run episodes through :class:`EpisodeRunner`, so an episode's result
does not depend on where it ran: each batch seeds torch, numpy, the env and the policy from its episode seed
(:func:`~gleam_ms.evaluation.starts.episode_seed`), and its start pose depends only on (seed, scene, episode).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import numpy as np

from gleam_ms.evaluation.environment import find_failing_scenes
from gleam_ms.evaluation.episode_metrics import episode_auc
from gleam_ms.evaluation.rollout import run_episode_batch
from gleam_ms.evaluation.settings import EvalSettings
from gleam_ms.evaluation.starts import StartPoses, episode_seed

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalEpisode:
    """One episode to run."""

    scene_index: int
    """Index in the scene spec (reported)."""
    pool_index: int
    """Index in the env's scene pool (``build_config_idxs``)."""
    scene: str
    group: str
    episode: int

    @property
    def key(self) -> str:
        return f"{self.scene}#{self.episode}"


@dataclass
class EpisodeResult:
    """A finished episode: its ``episodes.csv`` row and its coverage after keyframes ``0 .. budget``."""

    row: dict
    curve: np.ndarray


@dataclass
class BatchOutcome:
    """What running one batch gave."""

    results: list[EpisodeResult] = field(default_factory=list)
    failed_episodes: dict[str, str] = field(default_factory=dict)
    """``scene#episode`` -> error, for episodes whose rollout raised (left out; ``--resume`` retries them)."""
    failed_scenes: dict[str, str] = field(default_factory=dict)
    """Scene name -> error, for scenes that fail to load: every episode of theirs is skipped."""
    not_run: list[EvalEpisode] = field(default_factory=list)
    """The batch, when its scenes could not be built: those of ``failed_scenes`` are skipped, the others wait for
    another batch."""
    drawn_starts: dict[str, list[list[float]]] = field(default_factory=dict)
    """Start poses drawn for scenes that had none (scene -> all its poses), to merge into ``starts.json``."""


class EpisodeRunner:
    """Runs batches of ``num_envs`` episodes on one env, rebuilding its scenes when a batch needs others.

    Args:
        settings: the evaluation's settings.
        env: a ``GLEAM-Explore-v0`` env over ``pool``.
        policy: the policy to evaluate.
        pool: the env's scene pool (``EvalEpisode.pool_index`` indexes it).
        starts: the shared start poses; poses it lacks are drawn into it.
        starts_path: where to save ``starts`` whenever it changes, or None (the caller merges
            ``BatchOutcome.drawn_starts`` itself).
    """

    def __init__(self, settings: EvalSettings, env: "GleamExploreEnv", policy: Any, pool: list, starts: StartPoses,
                 starts_path: Optional[Path]) -> None:
        self.settings, self.env, self.policy, self.pool = settings, env, policy, pool
        self.base = env.unwrapped
        self.starts, self.starts_path = starts, starts_path
        self.current_scenes: Optional[list[int]] = None
        self.failed_scenes: dict[str, str] = {}
        """Scenes that failed to build here; their later batches are skipped without building them again."""

    def run_batch(self, batch: list[EvalEpisode]) -> BatchOutcome:
        """Run ``batch`` (at most ``num_envs`` episodes; the rest of the envs repeat its last episode)."""
        settings, base = self.settings, self.base
        known = {ep.scene: self.failed_scenes[ep.scene] for ep in batch if ep.scene in self.failed_scenes}
        if known:
            return BatchOutcome(failed_scenes=known, not_run=list(batch))
        n_envs = base.num_envs
        padded = batch + [batch[-1]] * (n_envs - len(batch))
        scene_idxs = [ep.pool_index for ep in padded]
        if scene_idxs != self.current_scenes:
            try:
                self.env.reset(seed=settings.seed, options={"reconfigure": True, "build_config_idxs": scene_idxs})
                self.current_scenes = scene_idxs
            except Exception as error:  # a scene that fails to build: report it, skip its episodes
                self.current_scenes = None  # the next batch rebuilds whatever is left
                failed: dict[str, str] = {}
                bad = find_failing_scenes(base.gt_config, {ep.pool_index for ep in batch}, self.pool, failed, error)
                if not bad:  # every scene loads on its own: not a scene problem
                    raise
                self.failed_scenes.update(failed)
                return BatchOutcome(failed_scenes=failed, not_run=list(batch))
        outcome = BatchOutcome()
        poses = [self._start_pose(b, ep, outcome) for b, ep in enumerate(padded)]
        if settings.starts and self.starts_path is not None:
            self.starts.save(self.starts_path)  # the folder always records the poses it used
        seeds = [episode_seed(settings.seed, ep.scene, ep.episode) for ep in padded]
        t0 = time.perf_counter()  # per episode: reset + steps (building a scene is a per-scene cost)
        try:
            results = run_episode_batch(self.env, self.policy, np.asarray(poses, np.float32), seeds, settings.budget)
        except Exception as error:  # noqa: BLE001 - one broken episode must not end a long benchmark
            if not settings.skip_failed_episodes:
                raise
            self.current_scenes = None  # rebuild before the next batch: the env may be in a bad state
            outcome.failed_episodes = {ep.key: f"{type(error).__name__}: {error}" for ep in batch}
            return outcome
        wall = (time.perf_counter() - t0) / len(batch)
        for b, ep in enumerate(batch):
            outcome.results.append(self._result(ep, seeds[b], poses[b], results[b], wall))
        return outcome

    def _start_pose(self, b: int, ep: EvalEpisode, outcome: BatchOutcome) -> np.ndarray:
        settings, starts = self.settings, self.starts
        pose = starts.get(ep.scene, settings.episodes_per_scene)
        if pose is None:
            if settings.starts and ep.scene in starts.poses:
                raise ValueError(f"{settings.starts} has {len(starts.poses[ep.scene])} start poses for "
                                 f"{ep.scene!r}, {settings.episodes_per_scene} episodes were asked for")
            if settings.starts:
                log.warning("[gleam_ms.evaluate] %s has no start poses for %s; drawing them from seed %s",
                            settings.starts, ep.scene, starts.seed)
            gt, counts = self.base.gt, int(self.base.gt.start_counts[b])
            pose = starts.draw(ep.scene, settings.episodes_per_scene, gt.start_cells[b, :counts].cpu().numpy(),
                               gt.origin_xy[b].cpu().numpy().astype(np.float64), self.base.cfg.map_cell_size_m)
            outcome.drawn_starts[ep.scene] = starts.poses[ep.scene]
            if self.starts_path is not None:
                starts.save(self.starts_path)
        return pose[ep.episode]

    def _result(self, ep: EvalEpisode, seed: int, pose: np.ndarray, r: dict, wall: float) -> EpisodeResult:
        settings = self.settings
        row = dict(policy=settings.policy, scene=ep.scene, group=ep.group, scene_index=ep.scene_index,
                   episode=ep.episode, episode_seed=seed, start_x=float(pose[0]), start_y=float(pose[1]),
                   start_yaw=float(pose[2]), wall_time_s=wall,
                   auc=episode_auc(r["curve"], settings.budget, self.base.cfg, r["end_reason"]),
                   **{k: r[k] for k in ("coverage", "coverage_3d", "chamfer", "chamfer_3d", "keyframes",
                                        "trajectory_length", "collisions", "rejected_goals", "success",
                                        "end_reason", "frontiers_left", "coverage_2d")})
        held = np.full(settings.budget + 1, r["curve"][-1])
        held[: len(r["curve"])] = r["curve"][: settings.budget + 1]
        return EpisodeResult(row=row, curve=held)
