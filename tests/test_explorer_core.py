"""The explorer core runs without a simulator: fed depth images from a file, it maps, plans, moves and counts coverage
exactly as the task does.

The task records a short episode (its four depth images, intrinsics and camera poses per keyframe, the actions, and
what it reported) to a file; a fresh interpreter in which importing SAPIEN or ManiSkill fails builds an
:class:`~gleam_ms.explorer.core.Explorer` over the same scene's ground truth and replays the file through it. Every
keyframe's coverage, map cells and pose must equal the task's, bit for bit (same machine, same torch).
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from test_layers import _run_blocked

SCENE = "procthor-4-room:test:1"
CAMERA = 32
STEPS = 5


def _record(path) -> dict:
    """Run a short FBE episode in the task and write its keyframes' images to ``path`` (npz)."""
    import gleam_ms  # noqa: F401 - registers the task
    from gleam_ms.core.constants import FREE, OCCUPIED
    from gleam_ms.policies import load_policy

    env = gym.make("GLEAM-Explore-v0", scenes=SCENE, render_backend="cpu", camera_width=CAMERA, camera_height=CAMERA)
    try:
        base = env.unwrapped
        obs, info = env.reset(seed=5)
        policy = load_policy("fbe", base, seed=5)
        policy.reset(base)
        start = np.concatenate([base.agent_xy[0].numpy(), base.agent_yaw[:1].numpy()])
        rays, actions, reports = [], [], []

        def report(info) -> dict:
            state = base.map_state()[0]
            return {"coverage": float(info["coverage"][0]), "coverage_3d": float(info["coverage_3d"][0]),
                    "free": int((state == FREE).sum()), "occupied": int((state == OCCUPIED).sum()),
                    "agent": base.agent_xy[0].tolist() + [float(base.agent_yaw[0])],
                    "collision": bool(info["collision"][0]), "rejected": bool(info["rejected_goal"][0])}

        # The images the mapper fused are the true ones here (no noise), so keyframe_rays() is what was rendered.
        rays.append([t[0].numpy() for t in base.keyframe_rays()])
        reports.append(report(info))
        for _ in range(STEPS):
            action = policy.act(obs, base)
            actions.append(action[0].numpy())
            obs, _, _, _, info = env.step(action)
            rays.append([t[0].numpy() for t in base.keyframe_rays()])
            reports.append(report(info))
    finally:
        env.close()
    np.savez(path, start=start, actions=np.stack(actions), depth_m=np.stack([r[0] for r in rays]),
             intrinsic=np.stack([r[1] for r in rays]), cam2world=np.stack([r[2] for r in rays]))
    return {"reports": reports}


REPLAY = """
import json, sys
import numpy as np
import torch
from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import FREE, OCCUPIED
from gleam_ms.explorer import Explorer
from gleam_ms.scene_builders.catalog import resolve_scenes
from gleam_ms.scene_builders.ground_truth import env_ground_truth_config
from gleam_ms.scene_builders.scene_tensors import stack_ground_truth

def replay(path):
    data = np.load(path)
    core = Explorer(cfg, gt, [scene.ground_truth])
    start = torch.as_tensor(data["start"], dtype=torch.float32)
    core.reset(torch.arange(1), start[None, :2], start[None, 2])
    out = []
    for k in range(len(data["depth_m"])):
        if k:
            core.move(torch.as_tensor(data["actions"][k - 1])[None], gt.collision)
        rays = [torch.as_tensor(data[name][k])[None] for name in ("depth_m", "intrinsic", "cam2world")]
        core.integrate(*rays)
        s, state = core.state, core.map_state()[0]
        out.append({{"coverage": float(s.coverage[0]), "coverage_3d": float(s.coverage_3d[0]),
                    "free": int((state == FREE).sum()), "occupied": int((state == OCCUPIED).sum()),
                    "agent": s.agent_xy[0].tolist() + [float(s.agent_yaw[0])], "collision": bool(s.collision[0]),
                    "rejected": bool(s.rejected_goal[0] != 0)}})
    return out


cfg = ExploreConfig(camera_width={camera}, camera_height={camera})
scene = resolve_scenes({scene!r})[0].load(gt_config=env_ground_truth_config(cfg))
gt = stack_ground_truth([scene.ground_truth], coverage_protocol=cfg.coverage_protocol,
                        drone_radius_m=cfg.drone_radius_m, device="cpu", geometries=[scene.geometry],
                        height_band_m=cfg.height_band_m)
out = [replay(path) for path in sys.argv[1:]]
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sapien", "mani_skill"))
assert not loaded, loaded
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    """The task's reports, and the core's replays of its recording and of a copy with one wrong image (a wall
    pushed 1 m closer in one camera), in one interpreter with the simulator blocked."""
    folder = tmp_path_factory.mktemp("explorer_core")
    task = _record(folder / "keyframes.npz")
    data = dict(np.load(folder / "keyframes.npz"))
    data["depth_m"][1, 0] = np.where(data["depth_m"][1, 0] > 1.5, data["depth_m"][1, 0] - 1.0, data["depth_m"][1, 0])
    np.savez(folder / "changed.npz", **data)
    code = REPLAY.format(camera=CAMERA, scene=SCENE)
    result = _run_blocked(code.replace("sys.argv[1:]", repr([str(folder / "keyframes.npz"),
                                                               str(folder / "changed.npz")])))
    assert result.returncode == 0, result.stderr[-3000:]
    replayed, changed = json.loads(result.stdout.strip().splitlines()[-1])
    return task["reports"], replayed, changed


def test_the_core_replays_the_task_from_depth_images_without_the_simulator(replays):
    task, replayed, _ = replays
    assert any(r["free"] for r in task) and task[-1]["coverage"] > task[0]["coverage"]
    assert replayed == task


def test_the_replay_can_fail(replays):
    """The wrong image changes what the core reports."""
    task, _, changed = replays
    assert changed != task
