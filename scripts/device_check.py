"""Staged smoke test of GLEAM-Explore-v0 on physx_cuda; stops at the first failing stage with its reason.

    python scripts/device_check.py                  # all five stages (needs CUDA), well under 10 minutes
    python scripts/device_check.py --cpu-stages     # what runs without a GPU (the renderer, stage 3's CPU side)
    python scripts/device_check.py --make-reference # re-render the stage-3 reference on the CPU backend

Stages:

1. preflight: CUDA, the PhysX GPU library, the renderer;
2. two envs on two small scenes: depth dtype / shape on CUDA, camera poses equal to the rig poses, coverage > 0;
3. the GPU depth images equal a CPU render of the same scenes and poses (``device_check_reference.npz``);
4. a step, a partial reset, a render, reconfigures with the GPU memory before and after (the old scene freed);
5. 64 envs (steps, an unsorted partial reset) and the B = 256 ops benchmark (``benchmarks/bench_ops.py``).

**The PhysX GPU library.** SAPIEN downloads ``libPhysXGpu_64.so`` on first GPU use (``sapien.physx.enable_gpu``)
from ``https://github.com/sapien-sim/physx-precompiled/releases/download/<version>/linux-so.zip`` into
``~/.sapien/physx/<version>/``, ``<version>`` being ``sapien.physx.version()`` (``105.1-physx-5.3.1.patch0``
for SAPIEN 3.0.3). On a machine without internet fetch that zip elsewhere and pass ``--physx-zip PATH``
(or unzip it into that folder yourself).

The script needs only an environment where ``torch`` (a CUDA build), ``mani_skill`` and ``gleam_ms`` import;
it installs nothing (``scripts/device_check.sh`` installs the package itself with ``--no-deps`` if needed).
Exit status: 0 when every stage passed, else the number of the failing stage.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import subprocess
import sys
import time
import weakref
import zipfile
from pathlib import Path
from typing import Callable, Optional

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")

import numpy as np

REPO = Path(__file__).resolve().parents[1]
REFERENCE = Path(__file__).with_name("device_check_reference.npz")
REFERENCE_SCENES = "procthor-4-room:train:2"
CAMERA_SIZE = 64
DEPTH_TOLERANCE_MM = 10
"""Per-pixel depth agreement between renderers; depth edges may rasterise one pixel apart."""
MAX_DIFFERENT_PIXELS = 0.02
"""Fraction of pixels allowed to differ by more than the tolerance (or in having a return at all)."""
MAX_RECONFIGURE_GROWTH_MIB = 512
"""GPU memory a reconfigure may leave behind beyond the first one (an old scene is several hundred MiB)."""


class StageFailure(RuntimeError):
    """A stage's check failed; the message says what and, where known, how to fix it."""


# ----------------------------------------------------------------------------------------------- pure checks
def compare_depth(got: np.ndarray, ref: np.ndarray, tolerance_mm: int = DEPTH_TOLERANCE_MM,
                  max_fraction: float = MAX_DIFFERENT_PIXELS) -> tuple[bool, str]:
    """Whether two int16-millimetre depth stacks agree; returns (ok, a one-line summary)."""
    got, ref = np.asarray(got), np.asarray(ref)
    if got.shape != ref.shape:
        return False, f"depth shape {got.shape} differs from the reference {ref.shape}"
    g, r = got.astype(np.int32), ref.astype(np.int32)
    differs = (np.abs(g - r) > tolerance_mm) | ((g == 0) != (r == 0))
    fraction = float(differs.mean())
    both = (g > 0) & (r > 0)
    median = float(np.median(np.abs(g - r)[both])) if both.any() else float("nan")
    text = (f"{100 * fraction:.2f}% of {differs.size} pixels differ by > {tolerance_mm} mm "
            f"(allowed {100 * max_fraction:.1f}%), median |difference| {median:.1f} mm")
    return fraction <= max_fraction, text


def camera_pose_errors(cam2world_gl: np.ndarray, rig_p: np.ndarray, rig_q: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and heading (rad) error of the four cameras against the rig.

    Args:
        cam2world_gl: (4, B, 4, 4) per camera (yaw k * 90 deg on the rig), OpenGL convention (looks along -z).
        rig_p: (B, 3) rig positions; rig_q: (B, 4) wxyz quaternions (yaw only).
    """
    rig_yaw = 2 * np.arctan2(rig_q[:, 3], rig_q[:, 0])
    pos = max(float(np.abs(c[:, :3, 3] - rig_p).max()) for c in cam2world_gl)
    heading = 0.0
    for k, c in enumerate(cam2world_gl):
        forward = -c[:, :3, 2]
        err = np.arctan2(forward[:, 1], forward[:, 0]) - (rig_yaw + k * math.pi / 2)
        heading = max(heading, float(np.abs((err + math.pi) % (2 * math.pi) - math.pi).max()))
    return pos, heading


def physx_library() -> tuple[Path, str]:
    """Where SAPIEN looks for the PhysX GPU library, and the zip it would download."""
    import sapien.physx

    version = sapien.physx.version()
    arch = "linux-aarch64-so" if platform.machine() in ("aarch64", "arm64") else "linux-so"
    url = f"https://github.com/sapien-sim/physx-precompiled/releases/download/{version}/{arch}.zip"
    return Path.home() / ".sapien" / "physx" / version / "libPhysXGpu_64.so", url


# ----------------------------------------------------------------------------------------------- env helpers
def make_env(num_envs: int, backend: str, scenes: str = REFERENCE_SCENES, **kwargs):
    import gymnasium as gym

    import gleam_ms

    if backend == "cpu":
        kwargs["render_backend"] = "cpu"
    else:
        kwargs["sim_backend"] = "physx_cuda"
    return gym.make(gleam_ms.ENV_ID, num_envs=num_envs, scenes=scenes, obs_mode="depth", camera_width=CAMERA_SIZE,
                    camera_height=CAMERA_SIZE, max_episode_steps=10_000, **kwargs)


def depth_stack(obs: dict, base) -> np.ndarray:
    """(B, 4, H, W) int16 depth of the four cameras from a ``obs_mode="depth"`` observation."""
    import torch

    return torch.stack([obs["sensor_data"][n]["depth"][..., 0] for n in base.CAMERA_NAMES], 1).cpu().numpy()


def check_camera_poses(base) -> str:
    import torch

    cams = np.stack([base._sensors[n].get_params()["cam2world_gl"].cpu().numpy() for n in base.CAMERA_NAMES])
    pose = base.rig.pose
    pos, heading = camera_pose_errors(cams, pose.p.cpu().numpy(), pose.q.cpu().numpy())
    agent = torch.cat([base.agent_xy, torch.full_like(base.agent_yaw, base.cfg.flight_height_m)[:, None]], 1)
    rig_err = float((pose.p - agent).abs().max())
    if pos > 1e-3 or heading > 1e-3 or rig_err > 1e-3:
        raise StageFailure(f"camera poses differ from the rig's by {pos:.4f} m / {heading:.4f} rad, the rig from the "
                           f"agent's by {rig_err:.4f} m")
    return f"cameras on the rig within {pos:.1e} m / {heading:.1e} rad"


def reference_poses() -> np.ndarray:
    with np.load(REFERENCE) as ref:
        return ref["poses"]


def render_reference_scenes(backend: str) -> tuple[np.ndarray, np.ndarray, object]:
    """Depth (S, 4, H, W) at the reference poses (scene s in env s on GPU, one after the other on CPU)."""
    poses = reference_poses()
    if backend == "cpu":
        env = make_env(1, "cpu")
        depth = []
        for s, pose in enumerate(poses):
            again = env.unwrapped.scene_idxs != [s]
            obs, _ = env.reset(seed=s, options=dict(reconfigure=again, build_config_idxs=[s], start_pose=pose))
            check_camera_poses(env.unwrapped)
            depth.append(depth_stack(obs, env.unwrapped)[0])
        env.close()
        return np.stack(depth), poses, None
    env = make_env(len(poses), "gpu")
    obs, _ = env.reset(seed=0, options=dict(reconfigure=True, build_config_idxs=list(range(len(poses))),
                                            start_pose=poses))
    return depth_stack(obs, env.unwrapped), poses, env


# ----------------------------------------------------------------------------------------------- stages
def preflight(gpu: bool, physx_zip: Optional[str]) -> str:
    notes = []
    import torch

    if torch.cuda.is_available():
        notes.append(f"CUDA {torch.version.cuda} on {torch.cuda.get_device_name(0)} (torch {torch.__version__})")
    elif gpu:
        raise StageFailure(f"torch {torch.__version__} sees no CUDA device (torch.version.cuda = {torch.version.cuda}); "
                           "run on a GPU machine with a CUDA build of torch")
    else:
        notes.append(f"no CUDA (torch {torch.__version__})")
    lib, url = physx_library()
    if physx_zip is not None:
        lib.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(physx_zip) as z:
            z.extractall(lib.parent)
    if lib.exists():
        notes.append(f"PhysX GPU library {lib}")
    elif gpu:
        raise StageFailure(f"{lib} is missing and SAPIEN would download it now. Without internet: fetch {url} "
                           f"elsewhere and pass --physx-zip PATH (or unzip it into {lib.parent})")
    else:
        notes.append(f"PhysX GPU library not staged ({lib}; from {url})")
    if gpu:
        import sapien.physx

        try:
            sapien.physx.enable_gpu()
        except Exception as err:  # noqa: BLE001 - one line: what failed to load
            raise StageFailure(f"sapien.physx.enable_gpu() failed: {err} (needs libcuda.so and {lib})") from err
    from gleam_ms.tools.check_renderer import check_renderer

    try:
        summary = check_renderer()
    except RuntimeError as err:
        raise StageFailure(str(err)) from err
    if gpu and "llvmpipe" in summary.lower():
        raise StageFailure(f"SAPIEN renders with {summary}: the GPU path needs the NVIDIA Vulkan driver "
                           "(its ICD json under /usr/share/vulkan/icd.d, or VK_ICD_FILENAMES pointing at it)")
    notes.append(f"renderer {summary}")
    return "; ".join(notes)


def two_envs(state: dict) -> str:
    import torch

    depth, poses, env = render_reference_scenes("gpu")
    state["env"] = env
    base = env.unwrapped
    obs = base.get_obs()
    d = obs["sensor_data"][base.CAMERA_NAMES[0]]["depth"]
    if not d.is_cuda or d.dtype != torch.int16 or tuple(d.shape) != (2, CAMERA_SIZE, CAMERA_SIZE, 1):
        raise StageFailure(f"depth must be int16 (2, {CAMERA_SIZE}, {CAMERA_SIZE}, 1) on CUDA, got "
                           f"{d.dtype} {tuple(d.shape)} on {d.device}")
    if not base.explorer.mapper.grid.log_odds.is_cuda:
        raise StageFailure("the maps must live on the GPU")
    poses_text = check_camera_poses(base)
    coverage = base.coverage.cpu().numpy()
    if not (coverage > 0).all():
        raise StageFailure(f"coverage after the first keyframe must be > 0 in every env, got {coverage}")
    state["depth"] = depth
    return f"int16 depth on {d.device}; {poses_text}; coverage {np.round(coverage, 3).tolist()}"


def depth_against_reference(depth: np.ndarray, cpu: bool = False) -> str:
    with np.load(REFERENCE) as ref:
        ok, text = compare_depth(depth, ref["depth"])
    if not ok:
        hint = (" (if the reference scenes changed on purpose, re-render it: "
                "python scripts/device_check.py --make-reference)") if cpu else ""
        raise StageFailure(f"depth differs from the CPU reference {REFERENCE.name}: {text}{hint}")
    return text


def used_gpu_mib() -> float:
    import torch

    free, total = torch.cuda.mem_get_info()
    return (total - free) / 2**20


def step_reset_render_reconfigure(state: dict) -> str:
    import torch

    env = state["env"]
    base = env.unwrapped
    before = base.keyframes.clone()
    env.step(np.array([0.3, 0.0, 0.2], np.float32))  # one unbatched action for both envs
    if not torch.equal(base.keyframes, before + 1):
        raise StageFailure(f"keyframes after a step: {base.keyframes.tolist()} (expected {(before + 1).tolist()})")
    kept = base.explorer.mapper.grid.log_odds[0].clone()
    env.reset(options=dict(env_idx=torch.tensor([1], device=base.device)))
    if not torch.equal(kept, base.explorer.mapper.grid.log_odds[0]) or int(base.keyframes[1]) != 0:
        raise StageFailure("a partial reset of env 1 must leave env 0's map alone and restart env 1")
    check_camera_poses(base)
    env.close()
    env = make_env(2, "gpu", render_mode="rgb_array",
                   human_render_camera_configs=dict(width=128, height=128, shader_pack="minimal"))
    base = env.unwrapped
    env.reset(seed=0, options=dict(reconfigure=True, build_config_idxs=[0, 1]))
    frame = env.render()
    if tuple(frame.shape[:1]) != (2,) or float(frame.float().std()) < 5:
        raise StageFailure(f"render() gave {tuple(frame.shape)} with pixel std {float(frame.float().std()):.1f}")
    memory = [used_gpu_mib()]
    for k in range(3):
        old = weakref.ref(base.scene)
        gc.collect()
        gc.disable()
        try:
            env.reset(seed=k, options=dict(reconfigure=True, build_config_idxs=[(k + 1) % 2, k % 2]))
            alive = old() is not None
        finally:
            gc.enable()
        if alive:
            raise StageFailure("the previous ManiSkillScene is still alive after a reconfigure")
        torch.cuda.synchronize()
        memory.append(used_gpu_mib())
    env.close()
    growth = memory[-1] - memory[1]
    text = "GPU memory used (MiB): " + " -> ".join(f"{m:.0f}" for m in memory)
    if growth > MAX_RECONFIGURE_GROWTH_MIB:
        raise StageFailure(f"{text}: reconfigures keep {growth:.0f} MiB (allowed {MAX_RECONFIGURE_GROWTH_MIB})")
    return f"step, partial reset, render {tuple(frame.shape)}; {text}"


def many_envs(num_envs: int, steps: int, scenes: str, remaining_s: float) -> str:
    import torch

    t0 = time.perf_counter()
    env = make_env(num_envs, "gpu", scenes=scenes)
    base = env.unwrapped
    env.reset(seed=0)
    made = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(torch.as_tensor(rng.uniform(-0.5, 0.5, (num_envs, 3)), dtype=torch.float32, device=base.device))
    torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    # Unsorted on purpose: ManiSkill writes pose rows to the reset envs in ascending order.
    picked = torch.tensor(list(dict.fromkeys(min(i, num_envs - 1) for i in (9, 2, 5))), device=base.device)
    others = torch.ones(num_envs, dtype=torch.bool, device=base.device)
    others[picked] = False
    kept = base.explorer.mapper.grid.log_odds[others].clone()
    env.reset(options=dict(env_idx=picked))
    check_camera_poses(base)
    if not torch.equal(kept, base.explorer.mapper.grid.log_odds[others]) or bool((base.keyframes[picked] != 0).any()):
        raise StageFailure(f"a partial reset of envs {picked.tolist()} must restart them and leave the others alone")
    env.close()
    bench = [sys.executable, str(REPO / "benchmarks" / "bench_ops.py"), "--device", "cuda", "--batches", "1,16,256",
             "--repeats", "7"]
    try:
        proc = subprocess.run(bench, capture_output=True, text=True, timeout=max(30.0, remaining_s), cwd=REPO)
    except subprocess.TimeoutExpired as err:
        raise StageFailure(f"bench_ops.py ran past the {remaining_s:.0f} s left of the 10-minute budget") from err
    print(proc.stdout, end="")
    if proc.returncode != 0:
        raise StageFailure(f"bench_ops.py failed: {proc.stderr.strip().splitlines()[-1:]}")
    return (f"{num_envs} envs made in {made:.0f} s; {steps} steps at {1000 * dt / steps:.1f} ms/step "
            f"({steps * num_envs / dt:.0f} env-steps/s); unsorted partial reset {picked.tolist()} OK; bench_ops OK")


# ----------------------------------------------------------------------------------------------- driver
def run_stage(number: int, name: str, check: Callable[[], str]) -> None:
    t0 = time.perf_counter()
    try:
        text = check()
    except StageFailure as err:
        print(f"stage {number} ({name}) FAILED: {err}", file=sys.stderr)
        raise SystemExit(number) from None
    except Exception as err:  # noqa: BLE001 - an unexpected error still stops here, named
        print(f"stage {number} ({name}) FAILED with {type(err).__name__}: {err}", file=sys.stderr)
        raise SystemExit(number) from err
    print(f"stage {number} ({name}): OK in {time.perf_counter() - t0:.1f} s: {text}", flush=True)


def make_reference() -> None:
    """Render the reference scenes on the CPU backend at sampled start poses and write the npz (atomically)."""
    from gleam_ms.core.atomic import atomic_path

    env = make_env(1, "cpu")
    poses, depth = [], []
    for s in range(2):
        again = env.unwrapped.scene_idxs != [s]
        obs, _ = env.reset(seed=s, options=dict(reconfigure=again, build_config_idxs=[s]))
        base = env.unwrapped
        poses.append([float(base.agent_xy[0, 0]), float(base.agent_xy[0, 1]), float(base.agent_yaw[0])])
        depth.append(depth_stack(obs, base)[0])
    env.close()
    with atomic_path(REFERENCE) as tmp:
        np.savez_compressed(tmp, poses=np.asarray(poses, np.float32), depth=np.stack(depth).astype(np.int16),
                            scenes=REFERENCE_SCENES)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes): poses {np.round(poses, 3).tolist()}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cpu-stages", action="store_true", help="run only what works without a GPU")
    parser.add_argument("--make-reference", action="store_true", help="re-render the stage-3 reference on CPU")
    parser.add_argument("--physx-zip", default=None, metavar="PATH", help="stage SAPIEN's PhysX GPU library from this zip")
    parser.add_argument("--num-envs", type=int, default=64, help="envs of stage 5")
    parser.add_argument("--steps", type=int, default=10, help="steps of stage 5")
    parser.add_argument("--scenes", default="procthor-4-room:train:8", help="scene spec of stage 5")
    parser.add_argument("--budget-s", type=float, default=480.0, help="time the whole check may take")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(min(4, os.cpu_count() or 1))
    if args.make_reference:
        make_reference()
        return 0
    start = time.perf_counter()
    if args.cpu_stages:
        run_stage(1, "preflight without GPU", lambda: preflight(False, args.physx_zip))
        run_stage(3, "CPU side: the reference re-rendered on CPU",
                  lambda: depth_against_reference(render_reference_scenes("cpu")[0], cpu=True))
        print("device_check --cpu-stages: OK")
        return 0
    state: dict = {}
    run_stage(1, "preflight", lambda: preflight(True, args.physx_zip))
    run_stage(2, "two envs on two scenes", lambda: two_envs(state))
    run_stage(3, "depth equals the CPU render", lambda: depth_against_reference(state["depth"]))
    run_stage(4, "step, partial reset, render, reconfigure", lambda: step_reset_render_reconfigure(state))
    run_stage(5, f"{args.num_envs} envs and the ops benchmark",
              lambda: many_envs(args.num_envs, args.steps, args.scenes,
                                args.budget_s - (time.perf_counter() - start)))
    print(f"device_check: OK in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
