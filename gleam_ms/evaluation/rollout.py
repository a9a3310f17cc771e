"""One batch of episodes, one per sub-env, from given start poses to their ends."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional, Sequence

import numpy as np
import torch

from gleam_ms.evaluation.episode_metrics import final_metrics

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv


def run_episode_batch(env: "GleamExploreEnv", policy: Any, poses: np.ndarray, seeds: Sequence[int], budget: int) -> list[dict]:
    """Run one episode in each sub-env from ``poses`` (B, 3) until all end; per-env metrics at their end.

    ``budget`` counts keyframes as the env's protocol does (with ``count_start_keyframe`` one step fewer).
    """
    from gleam_ms.core.presets import episode_steps

    base = env.unwrapped
    steps = episode_steps(budget, base.cfg.count_start_keyframe)
    b = base.num_envs
    torch.manual_seed(int(seeds[0]))
    np.random.seed(int(seeds[0]) % (2 ** 32))
    obs, info = env.reset(seed=int(seeds[0]), options={"start_pose": poses})
    policy.reset(base, None, seed=int(seeds[0]))
    curves = [[float(info["coverage"][i])] for i in range(b)]
    flights = [[float(info["trajectory_length"][i])] for i in range(b)]
    results: list[Optional[dict]] = [None] * b
    collisions = np.zeros(b, np.int64)
    rejected = np.zeros(b, np.int64)
    for step in range(steps):
        action = policy.act(obs, base)
        obs, _, terminated, truncated, info = env.step(action)
        ended = (torch.as_tensor(terminated) | torch.as_tensor(truncated)).cpu().numpy().reshape(-1)
        coverage = info["coverage"].cpu().numpy()
        flown = info["trajectory_length"].cpu().numpy()
        collisions += info["collision"].cpu().numpy().astype(np.int64)
        rejected += info["rejected_goal"].cpu().numpy().astype(np.int64)
        for i in range(b):
            if results[i] is not None:
                continue
            curves[i].append(float(coverage[i]))
            flights[i].append(float(flown[i]))
            if ended[i] or step == steps - 1:
                results[i] = final_metrics(base, info, i, curves[i], collisions[i], rejected[i], bool(ended[i]),
                                           flights[i])
        if all(r is not None for r in results):
            break
    return results  # type: ignore[return-value]
