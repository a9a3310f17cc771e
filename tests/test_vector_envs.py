"""Vector envs of the clients users already run start and step, or fail at once: never a silent hang.

Each client runs in a fresh interpreter with two torch threads, as on any multi-core machine (conftest's one
thread would hide the torch-after-fork deadlock of tasks/fork_safety.py), under a timeout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.render

ENV_KWARGS = dict(scenes="procthor-4-room:train", camera_width=32, camera_height=32, render_backend="cpu")
TIMEOUT_S = 120  # a healthy run takes ~20 s on 2 busy cores; the hang never ends


def _run(body: str, tmp_path) -> str:
    script = tmp_path / "client.py"
    script.write_text(textwrap.dedent("""
        import gymnasium as gym
        import torch
        import gleam_ms  # noqa: F401  (registers GLEAM-Explore-v0)
        torch.set_num_threads(2)
        ENV_KWARGS = {kwargs!r}
        if __name__ == "__main__":
    """).format(kwargs=ENV_KWARGS) + textwrap.indent(textwrap.dedent(body), "    "))
    # A session of its own, so that a hang is ended with its workers (hung workers never read their pipes).
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"hung for {TIMEOUT_S} s")
    assert proc.returncode == 0, err[-3000:]
    return out


def test_gymnasium_async_vector_env_with_defaults(tmp_path):
    out = _run("""
        env = gym.make_vec("GLEAM-Explore-v0", num_envs=2, vectorization_mode="async", **ENV_KWARGS)
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        print("coverage", [float(c) for c in info["coverage"]])
        env.close()
    """, tmp_path)
    assert "coverage" in out


def test_sb3_subproc_vec_env_with_the_default_and_fork_start_methods(tmp_path):
    out = _run("""
        from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
        from stable_baselines3.common.vec_env import SubprocVecEnv
        from gleam_ms.rl.wrappers import FlattenGleamObservation

        def make():
            import gleam_ms  # noqa: F401  (the workers register the env too)
            return CPUGymWrapper(FlattenGleamObservation(gym.make("GLEAM-Explore-v0", **ENV_KWARGS)))

        torch.ones(1 << 20).cumsum(0).sum()  # the trainer's own torch work starts the thread team before the fork
        for start_method in (None, "fork"):  # None: SB3's default (forkserver where there is one)
            venv = SubprocVecEnv([make], start_method=start_method)
            venv.reset()
            obs, reward, done, info = venv.step([venv.action_space.sample()])
            print(start_method, "reward", list(reward))
            venv.close()
    """, tmp_path)
    assert "None reward" in out and "fork reward" in out
