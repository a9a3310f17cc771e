"""Record what the task does, step by step, for fixed seeds: the fingerprint that proves a refactor changed nothing.

For each (scene, policy) pair it runs one short episode from a seeded start and records every step's reward,
coverage (2D and 3D), collision, rejected goal, termination, the agent's pose and the map's cell counts::

    python scripts/fingerprint.py --out tests/data/fingerprint.json     # write the reference
    python scripts/fingerprint.py --compare tests/data/fingerprint.json # exit 1 on any difference

``--compare`` is exact (bit-identical floats) unless ``--atol`` is given; ``tests/test_fingerprint.py`` runs the
comparison with a small tolerance on the floats, because the reference was rendered by lavapipe on one CPU
and LLVM may round the last bit differently on another. Refactors are checked exactly, on one machine,
before and after.

The exact comparison also covers the rendered frames (``env.render()``, fly-through frames and the bare
bird's-eye image of a few FBE steps, as SHA-256 digests): the video path has no tolerance to offer.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]

SCENES = ("procthor-4-room:test:1", "procthor-2-bed-2-bath:test:1", "diverse-offices:test:1")
"""Two procedural programs and one diverse family: axis-aligned boxes and angled, off-grid walls."""
POLICIES = ("random", "vacuum", "fbe", "checkpoints/gleam_ppo_cell_cpu.zip")
"""The heuristic baselines and the shipped PPO checkpoint (arg-max)."""
STEPS = 6
CAMERA = 64
SEED = 3


def policy_label(policy: str) -> str:
    return Path(policy).name if policy.endswith(".zip") else policy


def _step_record(base: Any, reward: torch.Tensor, terminated: Any, info: dict) -> dict:
    from gleam_ms.core.constants import FREE, OCCUPIED

    state = base.map_state()[0]
    return {
        "reward": float(reward.reshape(-1)[0]),
        "coverage": float(info["coverage"][0]),
        "coverage_3d": float(info["coverage_3d"][0]),
        "collision": bool(info["collision"][0]),
        "rejected_goal": bool(info["rejected_goal"][0]),
        "terminated": bool(torch.as_tensor(terminated).reshape(-1)[0]),
        "agent": [float(v) for v in base.agent_xy[0]] + [float(base.agent_yaw[0])],
        "free_cells": int((state == FREE).sum()),
        "occupied_cells": int((state == OCCUPIED).sum()),
    }


def run_episode(scene: str, policy_name: str, steps: int = STEPS, camera: int = CAMERA, seed: int = SEED) -> list:
    """Step records of one episode of ``policy_name`` in the first house of ``scene``."""
    import gymnasium as gym

    import gleam_ms  # noqa: F401 - registers the task
    from gleam_ms.evaluation.cli import control_mode_for
    from gleam_ms.policies import load_policy

    path = str(REPO / policy_name) if policy_name.endswith(".zip") else policy_name
    env = gym.make("GLEAM-Explore-v0", scenes=scene, render_backend="cpu", camera_width=camera,
                   camera_height=camera, control_mode=control_mode_for(path))
    try:
        base = env.unwrapped
        torch.manual_seed(seed)
        np.random.seed(seed)
        obs, info = env.reset(seed=seed)
        policy = load_policy(path, base, seed=seed)
        policy.reset(base, None, seed=seed)
        records = [{"coverage": float(info["coverage"][0]), "agent": [float(v) for v in base.agent_xy[0]]}]
        for _ in range(steps):
            obs, reward, terminated, truncated, info = env.step(policy.act(obs, base))
            records.append(_step_record(base, torch.as_tensor(reward), terminated, info))
            if bool(torch.as_tensor(terminated).reshape(-1)[0] | torch.as_tensor(truncated).reshape(-1)[0]):
                break
        return records
    finally:
        env.close()


def frame_digest(scene: str, steps: int = 3, seed: int = SEED) -> str:
    """SHA-256 of the frames of a few FBE steps in ``scene``: composed, fly-through and bare bird's-eye."""
    import hashlib

    import gymnasium as gym

    import gleam_ms  # noqa: F401 - registers the task
    from gleam_ms.policies import load_policy

    env = gym.make("GLEAM-Explore-v0", scenes=scene, render_backend="cpu", camera_width=CAMERA, camera_height=CAMERA,
                   render_mode="rgb_array", human_render_camera_configs=dict(width=192, height=192))
    digest = hashlib.sha256()

    def add(frame: torch.Tensor) -> None:
        digest.update(np.ascontiguousarray(frame.cpu().numpy()).tobytes())

    try:
        base = env.unwrapped
        obs, _ = env.reset(seed=seed)
        policy = load_policy("fbe", base, seed=seed)
        policy.reset(base, None, seed=seed)
        add(env.render())
        for _ in range(steps):
            obs, *_ = env.step(policy.act(obs, base))
            add(env.render())
            for frame in base.renderer.render_flythrough(2):
                add(frame)
        add(base.renderer.render_birdseye(show_drone=False))
        return digest.hexdigest()
    finally:
        env.close()


def fingerprint(scenes: Sequence[str] = SCENES, policies: Sequence[str] = POLICIES, frames: bool = True) -> dict:
    """``{"scene|policy": [step records]}`` for every pair (and the frame digests), plus where it was recorded."""
    from tqdm import tqdm

    torch.set_num_threads(1)
    pairs = [(s, p) for s in scenes for p in policies]
    episodes = {f"{s}|{policy_label(p)}": run_episode(s, p) for s, p in tqdm(pairs, desc="fingerprint")}
    record = {"cpu": platform.processor() or platform.machine(), "steps": STEPS, "camera": CAMERA, "seed": SEED,
              "episodes": episodes}
    if frames:
        record["frames"] = {s: frame_digest(s) for s in tqdm(scenes[::2], desc="frames")}
    return record


def differences(reference: dict, current: dict, atol: float = 0.0) -> list[str]:
    """Human-readable lines, one per differing value (empty when the fingerprints agree)."""
    out = []
    if atol == 0 and "frames" in current:
        for scene, digest in sorted(current["frames"].items()):
            if reference.get("frames", {}).get(scene) != digest:
                out.append(f"frames of {scene}: reference {reference.get('frames', {}).get(scene)}, now {digest}")
    for key in sorted(set(reference["episodes"]) | set(current["episodes"])):
        ref, cur = reference["episodes"].get(key), current["episodes"].get(key)
        if ref is None or cur is None:
            out.append(f"{key}: only in the {'current' if ref is None else 'reference'} fingerprint")
            continue
        if len(ref) != len(cur):
            out.append(f"{key}: {len(ref)} steps in the reference, {len(cur)} now")
        for step, (a, b) in enumerate(zip(ref, cur)):
            for field in sorted(set(a) | set(b)):
                if not _same(a.get(field), b.get(field), atol):
                    out.append(f"{key} step {step} {field}: reference {a.get(field)!r}, now {b.get(field)!r}")
    return out


def _same(a: Any, b: Any, atol: float) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, atol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b if atol == 0 else abs(a - b) <= atol
    return a == b


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", help="write the fingerprint to this JSON file")
    g.add_argument("--compare", help="compare with this reference JSON; exit 1 on any difference")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance on floats (default: exact)")
    args = p.parse_args(argv)
    current = fingerprint()
    if args.out:
        from gleam_ms.core.atomic import atomic_path

        with atomic_path(args.out) as tmp:
            tmp.write_text(json.dumps(current, indent=1) + "\n")
        print(f"wrote {args.out}: {len(current['episodes'])} episodes")
        return 0
    diff = differences(json.loads(Path(args.compare).read_text()), current, args.atol)
    print("\n".join(diff) if diff else f"identical to {args.compare}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
