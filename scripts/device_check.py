"""GPU check (needs CUDA): GLEAM-Explore-v0 with many envs on physx_cuda, in well under 3 minutes.

    python scripts/device_check.py [--num-envs 64] [--steps 20] [--scenes procthor:train]

Checks heterogeneous scenes per env, batched steps, partial resets, that maps stay on the GPU, and
prints env-steps/s. Exits non-zero with a message on the first failure.
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np
import torch

import gleam_ms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--scenes", default="procthor:train")
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("device_check: CUDA is not available on this machine", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    env = gym.make(gleam_ms.ENV_ID, num_envs=args.num_envs, sim_backend="physx_cuda", scenes=args.scenes,
                   max_episode_steps=10_000)
    base = env.unwrapped
    print(f"make: {time.perf_counter() - t0:.1f} s, scenes per env: {len(set(base.scene_idxs))} distinct")
    obs, info = env.reset(seed=0)
    assert obs["extra"]["ego_map"].is_cuda and base.map.log_odds.is_cuda, "maps must live on the GPU"
    assert obs["extra"]["ego_map"].shape == (args.num_envs, 128, 128)
    cov0 = info["coverage"].clone()
    assert torch.all(cov0 > 0), "every env must see something at its first keyframe"
    rng = np.random.default_rng(0)
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(args.steps):
        action = torch.as_tensor(rng.uniform(-0.5, 0.5, (args.num_envs, 3)), dtype=torch.float32, device=base.device)
        obs, reward, terminated, truncated, info = env.step(action)
    torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    print(f"{args.steps} steps x {args.num_envs} envs: {1000 * dt / args.steps:.1f} ms/step, "
          f"{args.steps * args.num_envs / dt:.0f} env-steps/s; mean coverage {float(info['coverage'].mean()):.3f}")
    # Partial reset: only envs 0..3 restart; the others keep their maps.
    before = base.map.log_odds[4:].clone()
    env.reset(options=dict(env_idx=torch.arange(4, device=base.device)))
    assert torch.equal(before, base.map.log_odds[4:]), "a partial reset must not touch other envs' maps"
    assert torch.all(base.keyframes[:4] == 0)
    env.close()
    print("device_check: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
