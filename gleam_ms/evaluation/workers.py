"""Evaluation episodes in Ray workers: each worker (an actor) keeps one env and takes whole scenes; the driver
is the one writer of the result folder.

A worker gets one scene at a time, as one call per batch of that scene's episodes (actor calls run in order), so
it builds each scene once and its results stream back episode by episode. Whichever worker runs an episode,
:class:`~gleam_ms.evaluation.episode_runner.EpisodeRunner` seeds it from (seed, scene, episode) alone, so the
rows are those of an in-process run. Rows reach ``episodes.csv`` in the order they finish; ``summary.json`` is
computed in spec order.

Failures are handled as in the in-process loop: a scene that fails to load is reported and skipped, an episode
that raises is reported and left out (``--resume`` retries it). A worker process that dies takes its pending
episodes with it (reported as failed episodes) and is replaced.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections import deque
from pathlib import Path
from typing import Any

from gleam_ms.evaluation.episode_runner import BatchOutcome, EpisodeRunner, EvalEpisode
from gleam_ms.evaluation.settings import EvalSettings
from gleam_ms.evaluation.starts import StartPoses

log = logging.getLogger(__name__)


class EvalWorker:
    """The body of one worker actor: an env over the whole scene pool and the policy, loaded once.

    Args:
        settings: the evaluation's settings.
        sources: the scenes of the evaluation (SceneSource); scenes that fail to load are left out of the pool.
        starts: the shared start poses known to the driver.
    """

    def __init__(self, settings: EvalSettings, sources: list, starts: StartPoses) -> None:
        from gleam_ms.evaluation.environment import make_env_skipping_broken
        from gleam_ms.policies import load_policy

        # Each actor holds one CPU: let lavapipe render on one thread too, instead of one per core of the
        # machine (read when the Vulkan device is created, so it must be set before the env is made).
        os.environ.setdefault("LP_NUM_THREADS", "1")
        self.failed_scenes: dict[str, str] = {}
        env, pool = make_env_skipping_broken(settings, sources, self.failed_scenes)
        self.names = {src.name: k for k, src in enumerate(pool)}
        policy = load_policy(settings.policy, env.unwrapped, seed=settings.seed, deterministic=not settings.stochastic,
                                 goal_mask=settings.goal_mask, trust_checkpoint=settings.trust_checkpoint)
        self.runner = EpisodeRunner(settings, env, policy, pool, starts, starts_path=None)

    def ready(self) -> dict[str, str]:
        """The scenes left out of the pool because they failed to load (name -> error)."""
        return self.failed_scenes

    def run_batch(self, batch: list[EvalEpisode]) -> BatchOutcome:
        """Run a batch of episodes of one scene (see :meth:`EpisodeRunner.run_batch`)."""
        missing = {ep.scene: self.failed_scenes[ep.scene] for ep in batch if ep.scene not in self.names}
        if missing:  # left out when the env was made: it failed to load
            return BatchOutcome(failed_scenes=missing, not_run=list(batch))
        return self.runner.run_batch([dataclasses.replace(ep, pool_index=self.names[ep.scene]) for ep in batch])

    def close(self) -> None:
        self.runner.env.close()


def scene_batches(todo: list[EvalEpisode], batch_size: int) -> deque[list[list[EvalEpisode]]]:
    """``todo`` grouped by scene (in order), each scene's episodes cut into batches of ``batch_size``."""
    by_scene: dict[str, list[EvalEpisode]] = {}
    for ep in todo:
        by_scene.setdefault(ep.scene, []).append(ep)
    return deque([eps[k:k + batch_size] for k in range(0, len(eps), batch_size)] for eps in by_scene.values())


def run_on_ray(settings: EvalSettings, sources: list, starts: StartPoses, starts_path: Path,
               todo: list[EvalEpisode], sink: Any) -> None:
    """Run ``todo`` on ``settings.workers`` Ray workers, recording every outcome through ``sink``
    (the runner's ``ResultSink``) and merging drawn start poses into ``starts_path``."""
    from gleam_ms.ray_cluster import connect

    ray, started = connect(settings.ray_address, settings.workers)
    from ray.exceptions import RayActorError

    # One CPU per worker; with --device gpu each worker also asks the cluster for a GPU of its own.
    worker_class = ray.remote(num_cpus=1, num_gpus=1 if settings.device == "gpu" else 0)(EvalWorker)
    workers = [worker_class.remote(settings, sources, starts) for _ in range(settings.workers)]
    scenes = scene_batches(todo, settings.num_envs)
    pending: dict[Any, tuple[int, list[EvalEpisode]]] = {}
    busy = [0] * len(workers)
    dead = [False] * len(workers)
    if settings.starts:
        starts.save(starts_path)  # the folder always records the poses it used

    def submit(w: int, batches: list[list[EvalEpisode]]) -> None:
        for batch in batches:
            pending[workers[w].run_batch.remote(batch)] = (w, batch)
            busy[w] += 1

    def feed(w: int) -> None:
        if dead[w]:  # its last pending call came back: a fresh worker takes its place
            workers[w], dead[w] = worker_class.remote(settings, sources, starts), False
        if scenes:
            submit(w, scenes.popleft())

    try:
        for failed in ray.get([worker.ready.remote() for worker in workers]):  # an env that cannot be made raises
            sink.failed_scenes.update(failed)
        for w in range(len(workers)):
            feed(w)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            w, batch = pending.pop(ref)
            busy[w] -= 1
            try:
                outcome = ray.get(ref)
            except RayActorError as error:  # the worker process died (the cause is in its log above)
                if not settings.skip_failed_episodes:
                    raise
                dead[w] = True
                outcome = BatchOutcome(failed_episodes={ep.key: f"worker died: {error}" for ep in batch})
            if outcome.drawn_starts:
                starts.poses.update(outcome.drawn_starts)
                starts.save(starts_path)
            if outcome.not_run:  # its scene failed to load: skip its episodes
                skipped = [ep for ep in outcome.not_run if ep.scene in outcome.failed_scenes]
                retry = [ep for ep in outcome.not_run if ep.scene not in outcome.failed_scenes]
                outcome.not_run = skipped
                if retry:
                    submit(w, [retry])
            sink.record(outcome)
            if busy[w] == 0:
                feed(w)
    finally:
        for worker in workers:
            ray.kill(worker)
        if started:
            ray.shutdown()
    if any(dead):
        log.warning("[gleam_ms.evaluate] a worker process died during the run; its episodes are reported as failed")
