"""What recording a video adds to a step of GLEAM-Explore-v0 on this machine (CPU backend).

    python benchmarks/bench_render.py [--steps 30] [--scenes procthor-4-room:test:1] [--size 512]
                                      [--shaders minimal,default] [--threads 1]

Prints one table of median milliseconds per step: a plain ``env.step`` (``render_mode=None``), a step of
the ``render_mode="rgb_array"`` env without rendering (the trajectory bookkeeping), ``env.render()``
split into the bird's-eye camera and the composition of the panels, step + render (what
``RecordEpisode`` does per step, without the mp4 encoding at the end), and the ratio to the plain step.
The two envs run in one process, interleaved step by step on the same seeded random actions (resetting
when an episode ends), so a busy machine slows both alike and the ratios stay meaningful.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")

import gymnasium as gym
import numpy as np
import torch

import gleam_ms


def _ms(samples) -> float:
    return 1000.0 * statistics.median(samples) if samples else float("nan")


def _make(args, render_mode, shader="minimal"):
    kwargs = dict(scenes=args.scenes, render_backend="cpu", max_episode_steps=10_000, render_mode=render_mode)
    if render_mode is not None:
        kwargs["human_render_camera_configs"] = dict(width=args.size, height=args.size, shader_pack=shader)
        kwargs["drone_visual_scale"] = 5.0
    return gym.make(gleam_ms.ENV_ID, **kwargs)


def _actions(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 0.5, size=(n, 3)).clip(-1, 1).astype(np.float32)


def bench(args, shader: str) -> dict[str, list[float]]:
    """Interleave a plain env and a recording env step by step, so both see the same machine load."""
    from mani_skill.envs.sapien_env import BaseEnv

    plain, env = _make(args, None), _make(args, "rgb_array", shader)
    base = env.unwrapped
    plain.reset(seed=args.seed)
    env.reset(seed=args.seed)
    out = {k: [] for k in ("plain", "step", "render", "camera", "panels", "flythrough")}
    for i, a in enumerate(_actions(args.steps + 2, args.seed)):
        t0 = time.perf_counter()
        _, _, p_term, p_trunc, _ = plain.step(a)
        t1 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        t2 = time.perf_counter()
        env.render()
        t3 = time.perf_counter()
        BaseEnv.render_rgb_array(base, "render_camera")  # the camera alone
        t4 = time.perf_counter()
        if i >= 2:  # drop warm-up
            out["plain"].append(t1 - t0)
            out["step"].append(t2 - t1)
            out["render"].append(t3 - t2)
            out["camera"].append(t4 - t3)
            out["panels"].append(max((t3 - t2) - (t4 - t3), 0.0))
            if args.flythrough and i % 5 == 0:
                t5 = time.perf_counter()
                frames = base.render_flythrough(args.flythrough)
                if frames:
                    out["flythrough"].append((time.perf_counter() - t5) / len(frames))
        if bool((p_term | p_trunc).any()):
            plain.reset()
        if bool((term | trunc).any()):
            env.reset()
    plain.close()
    env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--scenes", default="procthor-4-room:test:1")
    p.add_argument("--size", type=int, default=512, help="bird's-eye edge (the default render resolution)")
    p.add_argument("--shaders", default="minimal,default")
    p.add_argument("--flythrough", type=int, default=4, help="also time N fly-through frames every 5th step")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    rows = []
    for shader in [s.strip() for s in args.shaders.split(",") if s.strip()]:
        r = bench(args, shader)
        plain = _ms(r["plain"])
        step, render = _ms(r["step"]), _ms(r["render"])
        both = _ms([a + b for a, b in zip(r["step"], r["render"])])
        tag = f"[{shader}]"
        rows += [
            (f"{tag} env.step, render_mode=None", plain, 1.0),
            (f"{tag} env.step, render_mode=rgb_array, no render", step, step / plain),
            (f"{tag} env.render() total", render, render / plain),
            (f"{tag}   bird's-eye camera only", _ms(r["camera"]), _ms(r["camera"]) / plain),
            (f"{tag}   panels + overlays + composition", _ms(r["panels"]), _ms(r["panels"]) / plain),
            (f"{tag} step + render (RecordEpisode per step)", both, both / plain),
        ]
        if r["flythrough"]:
            rows.append((f"{tag} one fly-through frame", _ms(r["flythrough"]), _ms(r["flythrough"]) / plain))

    frame = f"{args.size + args.size // 16} x {args.size * 5 // 2}"
    print(f"\nGLEAM-Explore-v0 render cost, {args.scenes}, bird's-eye {args.size}^2 (frame {frame}), "
          f"{args.steps} steps, torch threads {args.threads}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus")
    width = max(len(r[0]) for r in rows) + 2
    print(f"{'stage':<{width}}{'median ms':>10}{'x plain step':>14}")
    print("-" * (width + 24))
    for name, ms, ratio in rows:
        print(f"{name:<{width}}{ms:>10.1f}{ratio:>14.2f}")


if __name__ == "__main__":
    main()
