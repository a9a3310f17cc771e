"""PPO with the GLEAM encoder on a small deterministic stand-in env: save, load, exact resume.

The stand-in has GLEAM's flat observation layout (smaller map) and fixed-length episodes whose reset
observation does not depend on any RNG, so a run resumed from a checkpoint at an episode boundary must
reproduce the continuous run bit for bit. That is exactly what the checkpoint format promises for the
trainer (weights, Adam state, counters, RNG streams); the real env's own state is not restored (see
gleam_ms/rl/checkpoints.py).
"""

import csv
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from gleam_ms.rl.callbacks import CheckpointCallback, EpisodeMetricsCallback
from gleam_ms.rl.checkpoints import (CheckpointError, export_policy, load_checkpoint, resolve_checkpoint,
                                     save_checkpoint)
from gleam_ms.rl.encoders import make_policy_kwargs
from gleam_ms.policies.flat_observation import flat_observation_space

REPO = Path(__file__).resolve().parents[1]
EPISODE = 4


def _episode_rows(path):
    """The CSV's rows without the wall-clock column: (timestep, env, return, length)."""
    with open(path, newline="") as f:
        return [(float(r["timestep"]), r["env"], r["r"], r["l"]) for r in csv.DictReader(f)]


class StandInEnv(gym.Env):
    """Deterministic env with GLEAM's observation layout (48 x 48 map, K = 5)."""

    def __init__(self, map_size=48, history=5):
        self.observation_space = flat_observation_space(map_size, history)
        self.action_space = gym.spaces.Box(-1, 1, (3,), np.float32)
        self.map_size, self.history = map_size, history

    def _obs(self):
        ego = np.zeros((self.map_size, self.map_size), np.uint8)
        ego[: 8 * (self.t + 1)] = 1 + self.t % 3
        return {"ego_map": ego, "pose_history": self.poses.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.poses, self.coverage = 0, np.zeros((self.history, 3), np.float32), 0.0
        return self._obs(), {}

    def step(self, action):
        action = np.clip(np.asarray(action, np.float32), -1, 1)
        self.poses = np.roll(self.poses, 1, 0)
        self.poses[0] = action
        gain = float(0.1 * (1 + action[0]) * (1 - self.coverage))
        self.coverage += gain
        self.t += 1
        truncated = self.t >= EPISODE
        info = {"coverage": self.coverage, "auc": self.coverage / 2, "success": False, "collision": action[1] > 0.9}
        return self._obs(), 100 * gain, False, truncated, info


def make_env():
    return VecMonitor(DummyVecEnv([StandInEnv, StandInEnv]), info_keywords=("coverage", "auc", "success", "collision"))


def new_model(env, seed=3):
    torch.manual_seed(0)
    return PPO("MultiInputPolicy", env, seed=seed, n_steps=EPISODE * 2, batch_size=8, n_epochs=2, learning_rate=1e-3,
               gamma=0.99, gae_lambda=0.95, vf_coef=0.8, ent_coef=0.01, device="cpu",
               policy_kwargs=make_policy_kwargs(extractor_kwargs=dict(token_dim=32, ff_dim=64, pose_hidden_dim=32),
                                                features_dim=64))


def params(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def test_ppo_trains_logs_episodes_and_resumes_exactly(tmp_path):
    steps_per_rollout = EPISODE * 2 * 2
    total = 4 * steps_per_rollout

    env = make_env()
    continuous = new_model(env)
    csv_path = tmp_path / "episodes.csv"
    ckpt = CheckpointCallback(tmp_path / "ckpt", save_freq=2 * steps_per_rollout, keep_last=5)
    continuous.learn(total, callback=CallbackList([EpisodeMetricsCallback(csv_path), ckpt]))
    env.close()
    assert continuous.num_timesteps == total
    rows = csv_path.read_text().strip().splitlines()
    assert rows[0].startswith("timestep") and len(rows) - 1 == total // EPISODE
    assert all(abs(e["l"] - EPISODE) < 1e-9 for e in continuous.ep_info_buffer)
    assert "coverage" in continuous.ep_info_buffer[-1]

    zip_path, meta = resolve_checkpoint(tmp_path / "ckpt")
    assert meta["num_timesteps"] == 2 * steps_per_rollout and zip_path.exists()
    assert not list((tmp_path / "ckpt").glob("*.tmp*")), "temporary files left behind"

    env = make_env()
    resumed, _ = load_checkpoint(zip_path, env=env, device="cpu")
    assert resumed.num_timesteps == 2 * steps_per_rollout
    continuous_episodes = _episode_rows(csv_path)
    resumed.learn(total - resumed.num_timesteps, reset_num_timesteps=False,
                  callback=EpisodeMetricsCallback(csv_path))
    env.close()
    assert resumed.num_timesteps == total
    # The episodes logged after the checkpoint were set aside, not repeated: the log reads as one run.
    assert _episode_rows(csv_path) == continuous_episodes
    aside = _episode_rows(tmp_path / "episodes.superseded.csv")
    assert aside == [r for r in continuous_episodes if r[0] > 2 * steps_per_rollout] and aside
    a, b = params(continuous), params(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed run differs from the continuous run"
    # Adam moments too.
    sa, sb = continuous.policy.optimizer.state_dict()["state"], resumed.policy.optimizer.state_dict()["state"]
    assert all(torch.equal(sa[i]["exp_avg"], sb[i]["exp_avg"]) for i in sa)


def test_same_seed_same_result_and_save_load_roundtrip(tmp_path):
    results = []
    for _ in range(2):
        env = make_env()
        model = new_model(env)
        model.learn(EPISODE * 2 * 2)
        env.close()
        results.append(params(model))
    assert all(torch.equal(results[0][k], results[1][k]) for k in results[0])

    path = save_checkpoint(model, tmp_path, args={"seed": 3}, name="final")
    meta = json.loads((tmp_path / "final.json").read_text())
    assert meta["num_timesteps"] == model.num_timesteps and meta["args"] == {"seed": 3}
    loaded = PPO.load(path, device="cpu")
    assert all(torch.equal(v, loaded.policy.state_dict()[k]) for k, v in params(model).items())
    obs = StandInEnv().reset()[0]
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(a1, a2)
    # The zip records every extractor argument (defaults included), so it survives default changes.
    assert {"token_dim", "num_layers", "pooling", "head_hidden_dim"} <= set(
        loaded.policy_kwargs["features_extractor_kwargs"])

    small = export_policy(path, tmp_path / "small.zip")
    assert small.stat().st_size < 0.7 * path.stat().st_size
    a3, _ = PPO.load(small, device="cpu").predict(obs, deterministic=True)
    assert np.array_equal(a1, a3)


def test_checkpoint_errors_are_clear(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        resolve_checkpoint(tmp_path / "nope.zip")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        resolve_checkpoint(tmp_path)
    env = make_env()
    model = new_model(env)
    path = save_checkpoint(model, tmp_path, name="m")
    env.close()
    other = VecMonitor(DummyVecEnv([lambda: StandInEnv(map_size=64)]))
    with pytest.raises(CheckpointError, match="does not fit"):
        load_checkpoint(path, env=other, device="cpu")
    other.close()


@pytest.mark.parametrize("argv,message", [  # tyro's errors (a flag, a type, a choice), then the script's own checks
    (["--no-such-flag"], "Unrecognized options: --no-such-flag"),
    (["--encoder", "resnet"], "invalid choice 'resnet' for argument '--encoder'"),
    (["--action-space", "medium"], "invalid choice 'medium' for argument '--action-space'"),
    (["--resume", "/nonexistent/ckpt.zip"], "does not exist"),
    (["--action-space", "cell", "--encoder", "cnn"], "spatial head on the LocoTransformer"),
    (["--num-envs", "3", "--n-steps", "10", "--batch-size", "128"], "multiple of --batch-size"),
])
def test_train_script_rejects_bad_input(train_ppo_script, argv, message, capsys):
    """In this process, through the script's own ``run_cli`` wrapper (one real subprocess below checks the exit)."""
    from gleam_ms.cli_errors import run_cli

    try:
        status = run_cli(train_ppo_script.main, argv)
    except SystemExit as stop:  # tyro's own errors
        status = stop.code
    err = capsys.readouterr().err
    assert status == 2 and message in err, err


def test_train_script_as_a_process_exits_2_on_bad_input():
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ppo.py"), "--no-such-flag"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Unrecognized options: --no-such-flag" in proc.stderr, proc.stderr


@pytest.fixture(scope="module")
def train_ppo_script():
    from example_scripts import load_example

    return load_example("train_ppo", "train_ppo_for_input_tests")


def test_train_script_help_lists_every_hyperparameter(train_ppo_script, capsys):
    with pytest.raises(SystemExit) as stop:
        train_ppo_script.main(["--help"])
    assert stop.value.code == 0
    stdout = capsys.readouterr().out
    for flag in ("--learning-rate", "--n-steps", "--batch-size", "--n-epochs", "--gamma", "--gae-lambda",
                 "--clip-range", "--vf-coef", "--ent-coef", "--curriculum", "--action-space", "--quick",
                 "--resume", "--scene-update-prob", "--no-random-starts", "--seed", "--out", "--total-timesteps",
                 "--log-std-init"):
        assert flag in stdout, flag
    assert "0.99" in stdout and "GAE" in stdout
    text = " ".join(stdout.split())
    assert "(default: 1) (default: None)" not in text  # --seed shows its real default, once


def test_log_std_init_reaches_the_policy(train_ppo_script):
    script = train_ppo_script
    assert script._policy_kwargs(script.parse_args([]))["log_std_init"] == 0.0  # SB3's default
    assert script._policy_kwargs(script.parse_args(["--log-std-init", "-0.7"]))["log_std_init"] == -0.7
