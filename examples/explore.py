"""Explore the built-in apartment with a baseline policy; print coverage per keyframe; save the map.

    python examples/explore.py                      # frontier explorer, built-in 4-room apartment
    python examples/explore.py --policy random --scenes procthor-8-room-3-bed:test --seed 3

Needs no downloads: the default scene is generated procedurally.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import gleam_ms
from gleam_ms.cli_common import add_budget, add_device, add_overrides, overrides, resolve_device
from gleam_ms.cli_errors import add_debug_flag, run_cli
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.policies import load_policy

MAP_COLORS = {UNKNOWN: (0.55, 0.55, 0.55), FREE: (0.96, 0.96, 0.96), OCCUPIED: (0.1, 0.1, 0.1)}


def save_map_png(env, path: Path, trajectory: list[np.ndarray]) -> None:
    """Top-down picture of the agent's global map with its trajectory (x to the right, y up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    state = env.map_state()[0].cpu().numpy()
    rgb = np.zeros((*state.shape, 3))
    for code, color in MAP_COLORS.items():
        rgb[state == code] = color
    layout = env.gt.layout[0].cpu().numpy()
    covered = env.covered[0].cpu().numpy()
    rgb[layout & ~covered] = (0.95, 0.55, 0.45)  # coverage target not seen yet
    origin, cell = env.gt.origin_xy[0].cpu().numpy(), env.cfg.map_cell_size_m
    extent = [origin[0], origin[0] + state.shape[0] * cell, origin[1], origin[1] + state.shape[1] * cell]
    fig, ax = plt.subplots(figsize=(7, 7 * state.shape[1] / state.shape[0] + 0.5))
    ax.imshow(rgb.transpose(1, 0, 2), origin="lower", extent=extent, interpolation="nearest")
    path_xy = np.array(trajectory)
    ax.plot(path_xy[:, 0], path_xy[:, 1], "-o", color="tab:blue", ms=3, lw=1.5, label="keyframes")
    ax.plot(*path_xy[0], "s", color="tab:green", ms=8, label="start")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"coverage {float(env.coverage[0]):.1%} after {int(env.keyframes[0])} keyframes "
                 "(red: walls not seen yet)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="fbe", help="random, vacuum, fbe or a PPO checkpoint .zip")
    parser.add_argument("--scenes", default="default", help="scene spec (see docs/scenes.md)")
    parser.add_argument("--seed", type=int, default=0)
    add_budget(parser, 50, "keyframes (moves) per episode")
    add_device(parser, "cpu", help="simulation and rendering: cpu (default: physx_cpu + lavapipe), gpu, or auto (gpu "
                                   "when CUDA is available)")
    add_overrides(parser)
    parser.add_argument("--out", type=Path, default=Path("outputs/explore"))
    args = add_debug_flag(parser).parse_args(argv)
    torch.set_num_threads(1)

    t0 = time.perf_counter()
    backend = dict(render_backend="cpu") if resolve_device(args.device) == "cpu" else dict(sim_backend="gpu")
    env = gym.make(gleam_ms.ENV_ID, scenes=args.scenes, max_episode_steps=args.budget, **backend,
                   **overrides(args.set))
    base = env.unwrapped
    policy = load_policy(args.policy, base, seed=args.seed)
    obs, info = env.reset(seed=args.seed)
    policy.reset(base)
    print(f"scene {base.scene_sources[base.scene_idxs[0]].name}, policy {policy.name}, "
          f"set-up {time.perf_counter() - t0:.1f} s")
    print(f"keyframe  0  coverage {float(info['coverage']):6.1%}  3D {float(info['coverage_3d']):6.1%}")
    trajectory = [base.agent_xy[0].cpu().numpy().copy()]
    t0 = time.perf_counter()
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs, base))
        trajectory.append(base.agent_xy[0].cpu().numpy().copy())
        event = "collision" if bool(info["collision"]) else "goal rejected" if bool(info["rejected_goal"]) else ""
        print(f"keyframe {int(info['keyframes']):2d}  coverage {float(info['coverage']):6.1%}  "
              f"3D {float(info['coverage_3d']):6.1%}  reward {float(reward):+6.2f}  {event}")
        if bool(terminated) or bool(truncated):
            break
    steps = int(info["keyframes"])
    print(f"done: coverage {float(info['coverage']):.1%}, 3D coverage {float(info['coverage_3d']):.1%}, "
          f"{float(info['trajectory_length']):.1f} m flown, {steps} keyframes, "
          f"{1000 * (time.perf_counter() - t0) / max(steps, 1):.0f} ms per keyframe")
    out = args.out / "final_map.png"
    save_map_png(base, out, trajectory)
    print(f"final map written to {out}")
    env.close()


if __name__ == "__main__":
    sys.exit(run_cli(main))
