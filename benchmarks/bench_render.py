"""What recording a video adds to a step of GLEAM-Explore-v0 on this machine (CPU backend).

    python benchmarks/bench_render.py [--steps 30] [--scenes procthor-4-room:test:1] [--size 512]
                                      [--shaders minimal,default] [--threads 1] [--depth-packs] [--no-video]

``--depth-packs`` first compares the depth cameras' shader packs: ManiSkill's ``minimal`` (what the task
used before, selected with ``sensor_configs=dict(shader_pack="minimal")``) against the task's depth-only
pack, two envs in one process, interleaved step by step on the same actions: the four depth captures alone
and the full ``env.step``, with a check that both give the same depth at every step.

Prints one table of median milliseconds per step: a plain ``env.step`` (``render_mode=None``), a step of
the ``render_mode="rgb_array"`` env without rendering (the trajectory bookkeeping), ``env.render()``
split into the bird's-eye camera and the composition of the panels, step + render (what
``RecordEpisode`` does per step, without the mp4 encoding at the end), and the ratio to the plain step.
The two envs run in one process, interleaved step by step on the same seeded random actions (resetting
when an episode ends), so a busy machine slows both alike. Each stage is given as wall-clock and as process
CPU time (all threads, lavapipe's included), which other jobs on the machine disturb less.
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

from gleam_ms.tasks import depth_rig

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


def bench(args, shader: str) -> tuple[dict, dict]:
    """Interleave a plain env and a recording env step by step, so both see the same machine load."""
    from mani_skill.envs.sapien_env import BaseEnv

    plain, env = _make(args, None), _make(args, "rgb_array", shader)
    base = env.unwrapped
    plain.reset(seed=args.seed)
    env.reset(seed=args.seed)
    out = {k: [] for k in ("plain", "step", "render", "camera", "panels", "flythrough")}
    cpu = {k: [] for k in out}
    clock = lambda: (time.perf_counter(), time.process_time())  # noqa: E731
    for i, a in enumerate(_actions(args.steps + 2, args.seed)):
        t0 = clock()
        _, _, p_term, p_trunc, _ = plain.step(a)
        t1 = clock()
        _, _, term, trunc, _ = env.step(a)
        t2 = clock()
        env.render()
        t3 = clock()
        BaseEnv.render_rgb_array(base, "render_camera")  # the camera alone
        t4 = clock()
        if i >= 2:  # drop warm-up
            for c, store in ((0, out), (1, cpu)):
                store["plain"].append(t1[c] - t0[c])
                store["step"].append(t2[c] - t1[c])
                store["render"].append(t3[c] - t2[c])
                store["camera"].append(t4[c] - t3[c])
                store["panels"].append(max((t3[c] - t2[c]) - (t4[c] - t3[c]), 0.0))
            if args.flythrough and i % 5 == 0:
                t5 = clock()
                frames = base.renderer.render_flythrough(args.flythrough)
                if frames:
                    t6 = clock()
                    out["flythrough"].append((t6[0] - t5[0]) / len(frames))
                    cpu["flythrough"].append((t6[1] - t5[1]) / len(frames))
        if bool((p_term | p_trunc).any()):
            plain.reset()
        if bool((term | trunc).any()):
            env.reset()
    plain.close()
    env.close()
    return out, cpu


def bench_depth_packs(args) -> list[tuple]:
    """Rows (name, minimal ms, depth-only ms) of wall and CPU time; raises if the depth differs."""
    envs = {}
    for name, extra in (("minimal", dict(sensor_configs=dict(shader_pack="minimal"))), ("depth-only", {})):
        envs[name] = gym.make(gleam_ms.ENV_ID, scenes=args.scenes, render_backend="cpu", max_episode_steps=10_000,
                              **extra)
        envs[name].reset(seed=args.seed)
    times = {(n, k, c): [] for n in envs for k in ("capture", "step") for c in (0, 1)}
    clock = lambda: (time.perf_counter(), time.process_time())  # noqa: E731
    for i, a in enumerate(_actions(args.steps + 2, args.seed)):
        depth = {}
        for name in (("minimal", "depth-only") if i % 2 else ("depth-only", "minimal")):  # alternate the order
            env = envs[name]
            t0 = clock()
            _, _, term, trunc, _ = env.step(a)
            t1 = clock()
            data = depth_rig.capture_depth(env.unwrapped, env.unwrapped.CAMERA_NAMES)
            t2 = clock()
            depth[name] = torch.stack([d["depth"] for d in data.values()])
            if i >= 2:
                for c in (0, 1):
                    times[(name, "step", c)].append(t1[c] - t0[c])
                    times[(name, "capture", c)].append(t2[c] - t1[c])
            if bool((term | trunc).any()):
                env.reset()
        if not torch.equal(depth["minimal"], depth["depth-only"]):
            raise SystemExit(f"step {i}: the depth-only pack's depth differs from the minimal pack's")
    for env in envs.values():
        env.close()
    return [(label, *[_ms(times[(n, key, c)]) for c in (0, 1) for n in ("minimal", "depth-only")])
            for label, key in (("4 depth captures", "capture"), ("full env.step", "step"))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--scenes", default="procthor-4-room:test:1")
    p.add_argument("--size", type=int, default=512, help="bird's-eye edge (the default render resolution)")
    p.add_argument("--shaders", default="minimal,default")
    p.add_argument("--flythrough", type=int, default=4, help="also time N fly-through frames every 5th step")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--depth-packs", action="store_true", help="compare the depth cameras' shader packs first")
    p.add_argument("--no-video", action="store_true", help="skip the video-recording table")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.depth_packs:
        rows = bench_depth_packs(args)
        print(f"\ndepth cameras' shader pack, {args.scenes}, 4 x 256^2, {args.steps} steps interleaved, "
              f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} cpus; median ms; depth identical at every step")
        print(f"{'stage':<20}{'wall minimal':>14}{'depth-only':>12}{'ratio':>7}{'CPU minimal':>13}{'depth-only':>12}"
              f"{'ratio':>7}")
        for name, wm, wd, cm, cd in rows:
            print(f"{name:<20}{wm:>14.1f}{wd:>12.1f}{wm / wd:>7.2f}{cm:>13.1f}{cd:>12.1f}{cm / cd:>7.2f}")
    if args.no_video:
        return

    rows = []
    for shader in [s.strip() for s in args.shaders.split(",") if s.strip()]:
        wall, cpu = bench(args, shader)
        tag = f"[{shader}]"

        def row(name, key=None, values=None):
            w = _ms(wall[key]) if key else _ms(values[0])
            c = _ms(cpu[key]) if key else _ms(values[1])
            rows.append((f"{tag} {name}", w, w / _ms(wall["plain"]), c, c / _ms(cpu["plain"])))

        row("env.step, render_mode=None", "plain")
        row("env.step, render_mode=rgb_array, no render", "step")
        row("env.render() total", "render")
        row("  bird's-eye camera only", "camera")
        row("  panels + overlays + composition", "panels")
        row("step + render (RecordEpisode per step)",
            values=([a + b for a, b in zip(wall["step"], wall["render"])],
                    [a + b for a, b in zip(cpu["step"], cpu["render"])]))
        if wall["flythrough"]:
            row("one fly-through frame", "flythrough")

    frame = f"{args.size + args.size // 16} x {args.size * 5 // 2}"
    print(f"\nGLEAM-Explore-v0 render cost, {args.scenes}, bird's-eye {args.size}^2 (frame {frame}), "
          f"{args.steps} steps, torch threads {args.threads}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus")
    try:
        load = "load average %.1f" % os.getloadavg()[0]
    except OSError:
        load = ""
    print(load)
    width = max(len(r[0]) for r in rows) + 2
    print(f"{'stage':<{width}}{'wall ms':>9}{'x plain':>9}{'cpu ms':>9}{'x plain':>9}")
    print("-" * (width + 36))
    for name, w, wr, c, cr in rows:
        print(f"{name:<{width}}{w:>9.1f}{wr:>9.2f}{c:>9.1f}{cr:>9.2f}")

if __name__ == "__main__":
    main()
