"""Record ManiSkill-style videos of an exploration policy, plus a final-map and a coverage-curve picture.

    python examples/record_video.py --policy fbe --scenes procthor-4-room:test --out videos/fbe
    python examples/record_video.py --policy random --episodes 2 --budget 30 --flythrough 6 --out videos/random
    python examples/record_video.py --policy runs/ppo/model.zip --scenes procthor-12-room:test:2 --out videos/ppo
    python examples/record_video.py --policy fbe --budget 20 --out videos/fbe --rerun videos/fbe/episode.rrd

Per episode ``k`` (0-based) it writes, into ``--out``:

* ``<k>.mp4``: the episode (ManiSkill's ``RecordEpisode``: the frame after reset and one per keyframe, or
  ``--flythrough N`` extra frames per step of the drone flying its planned path), plus ``traj.h5`` /
  ``traj.json`` (observations, actions, rewards, env states) unless ``--no-trajectory``;
* ``episode<k>_final.png``: the last composed frame; ``episode<k>_map.png``: the final global map panel;
* ``episode<k>_coverage.png``: coverage (and 3D surface coverage) against the keyframe index.

Frames come from ``env.render()`` (``render_mode="rgb_array"``): the composed bird's-eye / map / depth view
of :mod:`gleam_ms.tasks.rendering`. ``info_on_video`` stays off (ManiSkill 3.0.1 crashes with numpy 2.x;
the frame header already shows the numbers). ``--num-envs N > 1`` (GPU backend) runs N envs and records the
``--video-envs`` subset (default the first 4) tiled in one video per round of ``--budget`` steps (the envs
reset together). The bird's-eye edge ``--size`` shrinks until the tiled frame fits ``--max-frame``.

An ``--out`` that already holds files is refused (a new recording would overwrite its videos and trajectories);
``--force`` renames them ``*.bak`` first (:mod:`gleam_ms.core.output_folder`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")

import gymnasium as gym
import numpy as np
import torch

import gleam_ms
from gleam_ms.cli_common import add_budget, add_device, add_overrides, overrides
from gleam_ms.cli_errors import add_debug_flag, run_cli
from gleam_ms.policies import load_policy
from gleam_ms.core.output_folder import claim_folder, config_digest
from gleam_ms.tools.video_layout import DEFAULT_MAX_FRAME, parse_frame_bound, video_envs, video_frame_size, video_grid

MIN_SIZE = 64
"""Smallest bird's-eye edge, pixels: below it the frame's panels and text do not fit."""


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="fbe", help='"random", "vacuum", "fbe" or the path of an SB3 .zip')
    p.add_argument("--scenes", default="procthor-4-room:test", help="scene spec (see gleam_ms.scene_builders.catalog)")
    p.add_argument("--out", default="videos", help="output folder")
    p.add_argument("--episodes", type=int, default=1)
    add_budget(p, 50, "keyframe budget per episode (max_episode_steps)", old=("--steps",))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--flythrough", type=int, default=0, metavar="N",
                   help="N interpolated frames per step along the planned path (smooth videos; 0 = off)")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default 4 keyframes per second)")
    p.add_argument("--drone-scale", type=float, default=None,
                   help="visual scale of the Crazyflie model (default: 4 %% of the largest scene's width)")
    p.add_argument("--size", type=int, default=512, help="bird's-eye render edge in pixels (frame: 2.5x wide)")
    p.add_argument("--shader", default="minimal", choices=["minimal", "default"], help="bird's-eye shader")
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--video-envs", default=None, metavar="I,J,...",
                   help="env indices to record, comma-separated (default: the first 4)")
    p.add_argument("--max-frame", default="{}x{}".format(*DEFAULT_MAX_FRAME), metavar="WxH",
                   help="bound of the (tiled) video frame in pixels; --size shrinks to fit (default %(default)s)")
    add_device(p, default=None, old=("--backend",), dest="backend",
               help="sim/render backend: cpu or gpu (default, or auto: cpu for 1 env, gpu for more)")
    add_overrides(p)
    p.add_argument("--no-trajectory", action="store_true", help="do not write traj.h5 / traj.json")
    p.add_argument("--camera-size", type=int, default=None, help="depth camera width = height (default: task's)")
    p.add_argument("--force", action="store_true",
                   help="record into an --out that already holds files (they are renamed *.bak, never deleted)")
    p.add_argument("--rerun", default=None, metavar="FILE.rrd",
                   help="also write a 3D episode log for the Rerun viewer (pip install 'gleam-ms[rerun]'; env 0)")
    args = add_debug_flag(p).parse_args(argv)
    if args.size < MIN_SIZE:
        p.error(f"--size must be at least {MIN_SIZE} pixels (the bird's-eye render's edge), got {args.size}")
    return args


def video_frame(img, nrows: int) -> np.ndarray:
    """A (K, H, W, 3) render as RecordEpisode stores it: (H, W, 3), tiled in ``nrows`` rows when K > 1."""
    from mani_skill.utils.visualization.misc import tile_images

    arr = img.detach().cpu().numpy() if isinstance(img, torch.Tensor) else np.asarray(img)
    if arr.ndim == 3:
        return arr
    if len(arr) == 1:
        return arr[0]
    return tile_images(list(arr), nrows=nrows)


def save_coverage_plot(path: Path, coverage: list, coverage_3d: list, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ks = np.arange(len(coverage))
    ax.plot(ks, 100 * np.asarray(coverage), label="coverage (2D layout)", color="#1e90ff", lw=2)
    if coverage_3d and np.any(np.asarray(coverage_3d) > 0):
        ax.plot(ks, 100 * np.asarray(coverage_3d), label="3D surface coverage", color="#ff8c00", lw=1.5, ls="--")
    ax.set_xlabel("keyframe")
    ax.set_ylabel("coverage (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, max(1, len(coverage) - 1))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def record(args: argparse.Namespace) -> dict:
    from mani_skill.utils.wrappers.record import RecordEpisode
    import imageio.v2 as imageio

    out = Path(args.out)
    recording = {k: v for k, v in vars(args).items() if k not in ("out", "force", "debug")}
    for moved in claim_folder(out, "examples/record_video.py", config_digest(recording), force=args.force,
                              exclusive=True):
        print(f"set aside {moved}")
    backend = args.backend if args.backend in ("cpu", "gpu") else ("cpu" if args.num_envs == 1 else "gpu")
    shown = video_envs(args.video_envs, args.num_envs)
    nrows = video_grid(len(shown))[0]
    size = video_frame_size(len(shown), args.size, parse_frame_bound(args.max_frame))
    if size != args.size:
        print(f"bird's-eye edge {size} px instead of {args.size}: {len(shown)} frame(s) must fit {args.max_frame}")
    kwargs = dict(scenes=args.scenes, render_mode="rgb_array", num_envs=args.num_envs, max_episode_steps=args.budget,
                  human_render_camera_configs=dict(width=size, height=size, shader_pack=args.shader))
    if backend == "cpu":
        kwargs["render_backend"] = "cpu"
    else:
        kwargs["sim_backend"] = backend
    if args.camera_size:
        kwargs.update(camera_width=args.camera_size, camera_height=args.camera_size)
    kwargs.update(overrides(args.set))
    if args.drone_scale is not None:
        kwargs["drone_visual_scale"] = args.drone_scale
    else:  # size the drone for the scenes: probe them without building an env
        from gleam_ms.scene_builders.catalog import resolve_scenes

        widths = [float(np.max(np.diff(s.geometry().bounds[:, :2], axis=0))) for s in resolve_scenes(args.scenes)[:8]]
        kwargs["drone_visual_scale"] = float(np.clip(0.04 * max(widths) / 0.1, 1.0, 12.0))
    env = gym.make(gleam_ms.ENV_ID, **kwargs)
    fps = args.fps or 4.0 * (args.flythrough + 1)
    rec = RecordEpisode(env, str(out), save_trajectory=not args.no_trajectory, trajectory_name="traj", save_video=True, info_on_video=False,
                        max_steps_per_video=args.budget if args.num_envs > 1 else None, video_fps=fps,
                        source_type="gleam_ms", source_desc=f"examples/record_video.py --policy {args.policy}")
    rec.video_nrows = nrows  # ManiSkill tiles sqrt(num_envs) rows; only the shown envs are rendered
    base = env.unwrapped
    base.renderer.render_envs = shown
    policy = load_policy(args.policy, base, seed=args.seed)
    summary = dict(policy=args.policy, scenes=args.scenes, episodes=[])
    log3d = None
    if args.rerun:
        from gleam_ms.tools.rerun_log import EpisodeRerunLog

        log3d = EpisodeRerunLog(args.rerun)
    keyframe = 0  # the Rerun log's timeline runs on over episodes
    for ep in range(args.episodes):
        obs, info = rec.reset(seed=args.seed + ep)
        policy.reset(base, seed=args.seed + ep)
        coverage = [float(base.coverage[0])]
        coverage_3d = [float(base.surface_coverage.coverage()[0])] if hasattr(base, "surface_coverage") else []
        total_reward = torch.zeros(base.num_envs)
        if log3d is not None:
            log3d.new_episode()
            log3d.log_keyframe(keyframe, base, info)
        for t in range(args.budget):
            action = policy.act(obs, base)
            obs, reward, terminated, truncated, info = rec.step(action)
            total_reward += torch.as_tensor(reward).float().cpu().reshape(-1)
            if log3d is not None:
                keyframe += 1
                log3d.log_keyframe(keyframe, base, info, reward=torch.as_tensor(reward).float().cpu())
            if args.flythrough > 0 and rec.render_images:
                extra = [video_frame(f, nrows) for f in base.renderer.render_flythrough(args.flythrough)]
                rec.render_images[-1:-1] = extra  # before this step's keyframe frame
            coverage.append(float(info["coverage"].reshape(-1)[0]))
            if "coverage_3d" in info:
                coverage_3d.append(float(info["coverage_3d"].reshape(-1)[0]))
            done = terminated | truncated
            if base.num_envs == 1 and bool(done.any()):
                break
        final = base.render()
        name = base._scene(base.scene_idxs[0]).name if base.num_envs == 1 else args.scenes
        imageio.imwrite(out / f"episode{ep}_final.png", video_frame(final, nrows))
        map_panel = base.renderer._render_side_panels()["map"][list(shown)]
        imageio.imwrite(out / f"episode{ep}_map.png", video_frame(map_panel, nrows))
        save_coverage_plot(out / f"episode{ep}_coverage.png", coverage, coverage_3d,
                           f"{args.policy} on {name}: {100 * coverage[-1]:.1f}% after {len(coverage) - 1} keyframes")
        summary["episodes"].append(dict(scene=name, keyframes=len(coverage) - 1, coverage=coverage[-1],
                                        coverage_curve=coverage, reward=float(total_reward.mean())))
        print(f"episode {ep}: {name}  keyframes {len(coverage) - 1}  coverage {100 * coverage[-1]:.1f}%  "
              f"reward {float(total_reward.mean()):.2f}")
    if log3d is not None:
        log3d.close()
    rec.close()  # flushes the last video and the trajectory file
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print("wrote", ", ".join(sorted(p.name for p in out.iterdir())))
    return summary


def main(argv=None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(1)
    record(args)


if __name__ == "__main__":
    sys.exit(run_cli(main))
