"""examples/train_ppo.py end to end on the real env (tiny settings): train, save, resume, load, drive."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")
import gleam_ms  # noqa: F401

try:
    gym.spec("GLEAM-Explore-v0")
    HAVE_ENV = True
except Exception:  # pragma: no cover
    HAVE_ENV = False

pytestmark = [pytest.mark.render, pytest.mark.slow, pytest.mark.skipif(not HAVE_ENV, reason="GLEAM-Explore-v0 not registered")]

REPO = Path(__file__).resolve().parents[1]
TINY = ["--scenes", "default", "--num-envs", "1", "--camera-size", "64", "--max-episode-steps", "4",
        "--n-steps", "8", "--batch-size", "8", "--n-epochs", "1", "--checkpoint-freq", "8", "--no-progress-bar",
        "--seed", "5", "--torch-threads", "1"]


def _train(out, *extra):
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ppo.py"), *TINY, "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=240, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def _weights(path):
    from stable_baselines3 import PPO
    return PPO.load(path, device="cpu").policy.state_dict()


def test_train_resume_and_drive(tmp_path):
    _train(tmp_path / "a", "--total-timesteps", "16")
    meta = json.loads((tmp_path / "a" / "final.json").read_text())
    assert meta["num_timesteps"] == 16 and meta["args"]["seed"] == 5
    assert (tmp_path / "a" / "episodes.csv").read_text().count("\n") >= 1 + 16 // 4 - 1
    _train(tmp_path / "a", "--total-timesteps", "24", "--resume", str(tmp_path / "a" / "checkpoints"))
    assert json.loads((tmp_path / "a" / "final.json").read_text())["num_timesteps"] == 24

    # Same seed, same settings -> the same weights (CPU; the env is seeded at creation).
    _train(tmp_path / "b", "--total-timesteps", "16")
    wa = _weights(tmp_path / "a" / "checkpoints" / "step_0000000016.zip")
    wb = _weights(tmp_path / "b" / "final.zip")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)

    # The saved model loads with PPO.load and drives the env through flatten_observation.
    from stable_baselines3 import PPO
    from gleam_ms.policies.flat_observation import flatten_observation
    model = PPO.load(tmp_path / "a" / "final.zip", device="cpu")
    env = gym.make("GLEAM-Explore-v0", render_backend="cpu", scenes="default", camera_width=64, camera_height=64)
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(2):
            flat = {k: v.cpu().numpy() for k, v in flatten_observation(obs).items()}
            action, _ = model.predict(flat, deterministic=True)
            assert action.shape == (1, 3) and np.all(np.abs(action) <= 1)
            obs, *_ = env.step(action)
    finally:
        env.close()


def test_resume_with_a_different_observation_space_is_a_clear_error(tmp_path):
    _train(tmp_path / "a", "--total-timesteps", "8")
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ppo.py"), *TINY, "--out",
                           str(tmp_path / "a"), "--total-timesteps", "16", "--resume", str(tmp_path / "a" / "final.zip"),
                           "--env-kwargs", '{"pose_history_length": 10}'],
                          capture_output=True, text=True, timeout=240, cwd=REPO)
    assert proc.returncode == 2 and "does not fit this environment" in proc.stderr, proc.stderr[-3000:]


def test_cell_action_space_trains_and_drives(tmp_path):
    """--action-space cell: goal_cell env + spatial head, through the script; the model drives the env."""
    _train(tmp_path / "c", "--total-timesteps", "8", "--action-space", "cell")
    from stable_baselines3 import PPO
    from gleam_ms.rl.spatial_policy import SpatialGoalPolicy
    from gleam_ms.policies.flat_observation import flatten_observation
    model = PPO.load(tmp_path / "c" / "final.zip", device="cpu")
    assert isinstance(model.policy, SpatialGoalPolicy) and model.action_space.n == 128 * 128
    env = gym.make("GLEAM-Explore-v0", render_backend="cpu", scenes="default", camera_width=64, camera_height=64,
                   control_mode="goal_cell")
    try:
        obs, _ = env.reset(seed=0)
        flat = {k: v.cpu().numpy() for k, v in flatten_observation(obs).items()}
        action, _ = model.predict(flat, deterministic=True)
        assert action.shape == (1,) and 0 <= int(action[0]) < 128 * 128
        env.step(action)
    finally:
        env.close()


def test_dataclass_flags_follow_the_annotations():
    """Types come from the annotations themselves (not their spelling): Optional, lists and booleans work, and a type
    without a command-line form is refused by name."""
    import argparse
    from dataclasses import dataclass, field
    from typing import Optional

    from gleam_ms.cli_common import add_dataclass_arguments

    @dataclass
    class Options:
        seeds: list[int] = field(default_factory=lambda: [1, 2])
        rate: Optional[float] = None
        name: str = "x"
        fast: bool = False

    parser = argparse.ArgumentParser()
    add_dataclass_arguments(parser, Options)
    given = vars(parser.parse_args(["--seeds", "3", "4", "--rate", "0.5", "--fast"]))
    assert given == {"seeds": [3, 4], "rate": 0.5, "name": None, "fast": True}
    assert vars(parser.parse_args(["--no-fast"]))["fast"] is False

    @dataclass
    class Bad:
        mapping: dict = field(default_factory=dict)

    with pytest.raises(TypeError, match="mapping"):
        add_dataclass_arguments(argparse.ArgumentParser(), Bad)
